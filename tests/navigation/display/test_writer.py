"""Frame sequences and video: numbered PNGs equal to the frames, a video with every frame,
nothing half-written, one-line errors for an unusable directory."""

import cv2
import numpy as np
import pytest

from navigation.display.writer import FrameWriter, render_session
from planning.errors import FileAccessError, InputError

from .conftest import MM, state, tip_in_ct


def frames(n, h=120, w=160, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = np.zeros((h, w, 4), np.uint8)
        img[..., :3] = rng.integers(0, 255, 3, dtype=np.uint8)  # flat colour per frame
        img[..., 3] = 255
        out.append(img)
    return out


@pytest.mark.parametrize("video", ["guidance.avi", "guidance.mp4"])
def test_pngs_and_video(tmp_path, video):
    imgs = frames(6)
    with FrameWriter(tmp_path / "out", fps=10, video=video) as fw:
        paths = [fw.write(img) for img in imgs]
    assert [p.name for p in paths] == [f"frame_{i:06d}.png" for i in range(6)]
    for p, img in zip(paths, imgs):
        np.testing.assert_array_equal(
            cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB), img[..., :3]
        )
    cap = cv2.VideoCapture(str(tmp_path / "out" / video))
    got = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        got.append(frame)
    cap.release()
    assert len(got) == 6 and got[0].shape == (120, 160, 3)
    for frame, img in zip(got, imgs):  # lossy codecs: the flat colour survives
        bgr = img[0, 0, 2::-1].astype(int)
        assert np.abs(np.median(frame.reshape(-1, 3), axis=0) - bgr).max() <= 12
    assert not list((tmp_path / "out").glob(".*"))  # partial video renamed into place


def test_an_exception_leaves_no_partial_video(tmp_path):
    with pytest.raises(RuntimeError), FrameWriter(tmp_path, video="v.avi") as fw:
        fw.write(frames(1)[0])
        raise RuntimeError("interrupted")
    assert not (tmp_path / "v.avi").exists()
    assert not list(tmp_path.glob(".*"))
    assert (tmp_path / "frame_000000.png").exists()  # finished frames stay


def test_unusable_directory_is_a_one_line_file_access_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(FileAccessError, match="output directory") as err:
        FrameWriter(blocker / "frames")
    assert "\n" not in str(err.value)
    with pytest.raises(FileAccessError, match="output directory"):
        FrameWriter(blocker)


def test_bad_arguments_and_frames(tmp_path):
    with pytest.raises(InputError, match="video"):
        FrameWriter(tmp_path, video="guidance.gif")
    with pytest.raises(InputError, match="fps"):
        FrameWriter(tmp_path, fps=0)
    with pytest.raises(InputError, match="png/video"):
        FrameWriter(tmp_path, png=False, video=None)
    fw = FrameWriter(tmp_path, video=None)
    fw.write(frames(1)[0])
    with pytest.raises(InputError, match="frame 1 size"):
        fw.write(frames(1, h=60)[0])
    with pytest.raises(InputError, match="frame"):
        fw.write(np.zeros((10, 10), np.float32))
    fw.close()
    with pytest.raises(InputError, match="writer"):
        fw.write(frames(1)[0])


def test_render_session_writes_every_state(dash, phantom, tmp_path):
    states = [
        state(phantom, tip_in_ct(phantom, 0.0, 0.0, k * MM), timestamp=0.1 * k) for k in range(5)
    ]
    result = render_session(dash, states, FrameWriter(tmp_path, video="s.avi"))
    assert result.written.frames == 5 and len(result.written.pngs) == 5
    assert result.written.video == tmp_path / "s.avi" and result.written.video.stat().st_size > 0
    assert 0 < result.render_s <= result.total_s
    w, h = dash.size
    assert cv2.imread(str(result.written.pngs[-1])).shape == (h, w, 3)
