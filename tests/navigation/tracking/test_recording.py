"""Recording (navigation.tracking.recording) and replay (navigation.tracking.replay): round trip, determinism of
re-analysis, truncated and corrupted files."""

from __future__ import annotations

import struct
import warnings
import zlib

import numpy as np
import pytest

from navigation.markers.pose import MarkerPose, MarkerStatus
from navigation.tracking.record_codec import DEFAULT_FLOOR
from navigation.tracking.recording import MAGIC, VERSION, Recorder, RecordingWarning
from navigation.tracking.replay import (
    RecordingFrameSource,
    RecordingPoseSource,
    RecordingReader,
    read_recording,
)
from navigation.vision.frames import StereoFrame
from planning.errors import FileAccessError, InputError, RecordingError
from planning.se3 import random_transform


def _session(n: int, seed: int = 0, shape=(48, 64)):
    """n synthetic samples: noisy frames and a mix of ok / partial / missing markers."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = 10.0 + i / 48.0
        frame = StereoFrame(
            rng.integers(0, 256, shape, dtype=np.uint8),
            rng.integers(0, 256, shape, dtype=np.uint8),
            t,
            i,
        )
        T = random_transform(rng, max_translation=0.3)
        poses = {
            "T": MarkerPose(
                "T", MarkerStatus.OK, T, float(rng.uniform(1e-5, 1e-4)), (0, 1, 2, 3, 4), t
            ),
            "L": MarkerPose("L", MarkerStatus.PARTIAL, random_transform(rng), 2e-4, (0, 2, 3), t)
            if i % 3
            else MarkerPose.missing("L", t),
        }
        guidance = {"status": "valid" if i % 3 else "invalid", "lateral_mm": float(rng.normal())}
        robot = {"q": rng.normal(size=6), "mode": "drill"}
        points = rng.normal(size=(7, 3))
        out.append((t, frame, poses, guidance, robot, points))
    return out


def _record(path, session, frames=True, **kw):
    with Recorder(path, frames=frames, info={"rig": "bumblebee2", "n": len(session)}, **kw) as rec:
        for t, frame, poses, guidance, robot, points in session:
            assert rec.record(t, poses, frame=frame, guidance=guidance, robot=robot, points=points)
    return rec.close()


def _assert_same_pose(a: MarkerPose, b: MarkerPose):
    assert (a.name, a.status, a.leds_used, a.timestamp) == (
        b.name,
        b.status,
        b.leds_used,
        b.timestamp,
    )
    if a.T_cam_marker is None:
        assert b.T_cam_marker is None
    else:
        np.testing.assert_allclose(a.T_cam_marker, b.T_cam_marker, rtol=0, atol=1e-15)
    assert a.rms == pytest.approx(b.rms, rel=1e-12, nan_ok=True)


def _stored(image, codec):
    """What a codec gives back: every pixel, or (spots) those above the floor, others 0."""
    return image if codec != "spots" else np.where(image > DEFAULT_FLOOR, image, 0)


@pytest.mark.parametrize("codec", ["spots", "zlib", "raw"])
def test_round_trip_keeps_everything(tmp_path, codec):
    session = _session(12)
    path = tmp_path / "s.dnrec"
    summary = _record(path, session, codec=codec)
    assert summary.records == 12 and summary.dropped == 0 and summary.error is None
    assert path.is_file() and not (tmp_path / "s.dnrec.partial").exists()
    assert path.read_bytes()[:8] == MAGIC
    assert (path.stat().st_mode & 0o777) == 0o600  # patient data
    reader = RecordingReader(path, strict=True)
    assert reader.meta["info"] == {"rig": "bumblebee2", "n": 12} and reader.has_frames
    assert reader.version == VERSION and reader.image_codec.name == codec
    records = list(reader)
    assert reader.complete and reader.problem is None and reader.last_good == 13
    assert reader.end["records"] == 12
    assert len(records) == 12
    for rec, (t, frame, poses, guidance, robot, points) in zip(records, session):
        assert rec.timestamp == t and rec.index == frame.index
        np.testing.assert_array_equal(rec.frame.left, _stored(frame.left, codec))
        np.testing.assert_array_equal(rec.frame.right, _stored(frame.right, codec))
        assert rec.frame.left.dtype == np.uint8 and rec.frame.left.shape == frame.left.shape
        assert set(rec.markers) == set(poses)
        for name in poses:
            _assert_same_pose(rec.markers[name], poses[name])
        assert rec.data["guidance"] == guidance
        np.testing.assert_allclose(rec.data["robot"]["q"], robot["q"], rtol=1e-15)
        np.testing.assert_allclose(np.array(rec.data["points_mm"]) / 1000.0, points, rtol=1e-15)


def test_replay_sources(tmp_path):
    session = _session(6, seed=1)
    path = tmp_path / "s.dnrec"
    _record(path, session, codec="zlib")
    with RecordingFrameSource(path) as frames:
        got = list(frames)
    assert [f.index for f in got] == list(range(6))
    np.testing.assert_array_equal(got[4].left, session[4][1].left)
    with RecordingPoseSource(path) as poses:
        pfs = list(poses)
    assert [pf.timestamp for pf in pfs] == [s[0] for s in session]
    _assert_same_pose(pfs[2].poses["L"], session[2][2]["L"])
    assert pfs[0].poses["L"].status is MarkerStatus.MISSING
    assert pfs[1].extra["guidance"]["status"] == "valid"
    # a recording without frames replays poses only
    path2 = tmp_path / "poses.dnrec"
    _record(path2, session, frames=False)
    assert path2.stat().st_size < path.stat().st_size / 5
    assert all(r.frame is None for r in read_recording(path2))
    with pytest.raises(
        InputError, match=r"recording: .*expected a recording made with stereo frames"
    ):
        RecordingFrameSource(path2)


def _offsets(path):
    """Byte offset of every record (meta first), parsed independently of the reader."""
    data = path.read_bytes()
    pos, out = 16, []
    while pos < len(data):
        jl, bl, _ = struct.unpack_from("<III", data, pos)
        out.append(pos)
        pos += 12 + jl + bl
    return data, out


@pytest.mark.parametrize("cut", ["mid_record", "mid_header", "no_end"])
def test_truncated_file_replays_up_to_last_good_record(tmp_path, cut):
    session = _session(8, seed=2)
    path = tmp_path / "s.dnrec"
    _record(path, session, codec="zlib")
    data, offs = _offsets(path)  # offs[0] meta, offs[1..8] samples, offs[9] end
    keep = {"mid_record": offs[6] + 100, "mid_header": offs[6] + 5, "no_end": offs[9]}[cut]
    bad = tmp_path / "cut.dnrec"
    bad.write_bytes(data[:keep])
    if cut == "no_end":
        with pytest.warns(RecordingWarning, match=r"no end record.*last good record \(seq 8\)"):
            records = read_recording(bad)
        assert len(records) == 8
        return
    with pytest.warns(RecordingWarning, match=r"replay stops after the last good record \(seq 5\)"):
        records = read_recording(bad)
    assert [r.seq for r in records] == [1, 2, 3, 4, 5]
    with pytest.raises(RecordingError, match=r"at byte \d+; last good record is seq 5") as err:
        read_recording(bad, strict=True)
    assert err.value.last_good == 5 and err.value.offset == offs[6]
    with pytest.warns(RecordingWarning):
        replayed = list(RecordingFrameSource(bad))
    assert len(replayed) == 5
    np.testing.assert_array_equal(replayed[-1].left, session[4][1].left)


def test_corrupted_byte_is_caught_by_the_crc(tmp_path):
    session = _session(8, seed=3)
    path = tmp_path / "s.dnrec"
    _record(path, session)
    data, offs = _offsets(path)
    for victim, where in ((3, 200), (7, 40)):  # inside the image blob / inside the JSON
        corrupt = bytearray(data)
        corrupt[offs[victim] + 12 + where] ^= 0x01
        bad = tmp_path / f"bad{victim}.dnrec"
        bad.write_bytes(bytes(corrupt))
        with pytest.warns(RecordingWarning, match=rf"CRC mismatch.*seq {victim - 1}\)"):
            recs = read_recording(bad)
        assert len(recs) == victim - 1
    # a corrupted length field is recognised without reading gigabytes
    corrupt = bytearray(data)
    corrupt[offs[2] : offs[2] + 4] = struct.pack("<I", 0xFFFFFFF0)
    (tmp_path / "len.dnrec").write_bytes(bytes(corrupt))
    with pytest.raises(RecordingError, match=r"corrupted record lengths.*seq 1"):
        read_recording(tmp_path / "len.dnrec", strict=True)


def test_valid_crc_but_bad_content_and_not_a_recording(tmp_path):
    session = _session(3, seed=4)
    path = tmp_path / "s.dnrec"
    _record(path, session)
    data, offs = _offsets(path)
    # splice in a record with a correct CRC but an out-of-order seq
    js = b'{"kind":"sample","seq":99}'
    lengths = struct.pack("<II", len(js), 0)
    forged = lengths + struct.pack("<I", zlib.crc32(js, zlib.crc32(lengths))) + js
    bad = tmp_path / "forged.dnrec"
    bad.write_bytes(data[: offs[2]] + forged + data[offs[2] :])
    with pytest.warns(RecordingWarning, match=r"seq 99 out of order"):
        assert len(read_recording(bad)) == 1
    (tmp_path / "x.dnrec").write_bytes(b"hello world, not a recording")
    with pytest.raises(RecordingError, match=r"not a dentnav recording"):
        RecordingReader(tmp_path / "x.dnrec")
    (tmp_path / "h.dnrec").write_bytes(data[:20])  # header, then half a meta record
    with pytest.raises(RecordingError, match=r"unreadable meta record"):
        RecordingReader(tmp_path / "h.dnrec")
    with pytest.raises(FileAccessError, match=r"expected an existing recording"):
        RecordingReader(tmp_path / "none.dnrec")


def test_crash_leaves_a_replayable_partial_file(tmp_path):
    session = _session(5, seed=5)
    path = tmp_path / "s.dnrec"
    rec = Recorder(path)
    for t, frame, poses, *_ in session:
        rec.record(t, poses, frame=frame)
    rec._stop.set()  # simulate the process dying: writer stops, no end record, no rename
    rec._thread.join()
    rec._fh.flush()
    partial = tmp_path / "s.dnrec.partial"
    assert partial.is_file() and not path.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingWarning)
        reader = RecordingReader(partial)
        assert len(list(reader)) == 5 and not reader.complete
    rec._fh.close()
    with pytest.raises(FileAccessError, match=r"no leftover \.partial file"):
        Recorder(path)  # never truncates the remains of a crashed session


def test_refusals_and_full_queue(tmp_path):
    path = tmp_path / "s.dnrec"
    path.write_bytes(b"")
    with pytest.raises(FileAccessError, match=r"expected a path that does not exist yet"):
        Recorder(path)
    with pytest.raises(FileAccessError, match=r"existing directory"):
        Recorder(tmp_path / "no" / "dir.dnrec")
    with pytest.raises(InputError, match=r"queue_size"):
        Recorder(tmp_path / "q.dnrec", queue_size=0)
    # a queue of 1 with a burst of big frames: records are dropped, never blocked on
    session = _session(40, seed=6, shape=(480, 640))
    rec = Recorder(tmp_path / "burst.dnrec", queue_size=1, overwrite=True)
    accepted = sum(rec.record(t, p, frame=f) for t, f, p, *_ in session)
    summary = rec.close()
    assert summary.dropped == 40 - accepted and summary.records == accepted
    assert rec.record(0.0, {}) is False  # closed
    recs = read_recording(tmp_path / "burst.dnrec", strict=True)
    assert len(recs) == accepted
    assert recs[-1].data["dropped"] <= summary.dropped


def test_retracking_a_recording_is_deterministic(tmp_path):
    """Same recorded images → same tracker output, run after run, equal to what was recorded."""
    from navigation.markers.geometry import default_markers
    from navigation.sim.scene import DEFAULT_ROLES, simulated_pose_source
    from navigation.tracking.tracker import Tracker
    from navigation.vision.camera import bumblebee2

    path = tmp_path / "sim.dnrec"
    live = simulated_pose_source(DEFAULT_ROLES, n_frames=10, stray=3, seed=7, keep_frames=True)
    recorded = []
    with Recorder(path, info={"rig": "bumblebee2"}) as rec:  # default codec: spots
        for pf in live:
            recorded.append(pf)
            assert rec.record_pose_frame(pf, guidance={"status": "n/a"})
    assert sum(p.has_pose for pf in recorded for p in pf.poses.values()) >= 25  # a real scene
    # spots: a few kB per 640×480 pair (raw: 614 kB), exact for the tracker's threshold
    assert path.stat().st_size / 10 < 12_000
    with RecordingFrameSource(path) as frames:
        assert (
            frames.floor
            == DEFAULT_FLOOR
            < Tracker(bumblebee2(), default_markers()).config.blob.threshold
        )

    def retrack():
        tracker = Tracker(bumblebee2(), default_markers())
        with RecordingFrameSource(path, strict=True) as frames:
            return [tracker.process(f) for f in frames]

    first, second = retrack(), retrack()
    assert len(first) == len(second) == len(recorded) == 10
    for a, b, pf in zip(first, second, recorded):
        assert a.timestamp == b.timestamp == pf.timestamp
        for name, pa in a.markers.items():
            pb = b.markers[name]
            assert pa.status == pb.status and pa.leds_used == pb.leds_used
            if pa.T_cam_marker is None:
                assert pb.T_cam_marker is None
            else:
                np.testing.assert_array_equal(pa.T_cam_marker, pb.T_cam_marker)  # bitwise
            _assert_same_pose(pa, pf.poses[name])  # and what the live run produced
        np.testing.assert_array_equal(a.points.points, b.points.points)
    # the pose replay gives back the live results without re-tracking
    with RecordingPoseSource(path, strict=True) as poses:
        for pf_replay, pf in zip(poses, recorded):
            for name in pf.poses:
                _assert_same_pose(pf_replay.poses[name], pf.poses[name])
            np.testing.assert_allclose(
                np.array(pf_replay.extra["points_mm"]) / 1000.0, pf.extra.points, atol=1e-15
            )


def test_format_1_files_still_replay_and_later_versions_are_refused(tmp_path):
    """A version-1 file (raw images, specs without a codec) reads as before."""
    from navigation.tracking.recording import FILE_HEADER, FORMAT, _pack_record

    session = _session(3, seed=8)
    meta = {"kind": "meta", "seq": 0, "format": FORMAT, "version": 1, "frames": True, "info": {}}
    parts = [FILE_HEADER.pack(MAGIC, 1, 0, 0), _pack_record(meta)]
    for k, (t, frame, *_) in enumerate(session, start=1):
        specs = [{"name": n, "dtype": "uint8", "shape": list(frame.left.shape)}
                 for n in ("left", "right")]  # fmt: skip
        doc = {"kind": "sample", "seq": k, "t": t, "wall": 0.0, "index": frame.index,
               "markers": [], "guidance": None, "robot": None, "points_mm": None,
               "dropped": 0, "blobs": specs}  # fmt: skip
        parts.append(_pack_record(doc, [frame.left.data, frame.right.data]))
    parts.append(_pack_record({"kind": "end", "seq": 4, "records": 3, "dropped": 0}))
    old = tmp_path / "v1.dnrec"
    old.write_bytes(b"".join(parts))
    reader = RecordingReader(old, strict=True)
    assert reader.version == 1 and reader.image_codec.name == "raw"
    got = list(reader)
    assert len(got) == 3 and reader.complete
    for rec, (_, frame, *_) in zip(got, session):
        np.testing.assert_array_equal(rec.frame.left, frame.left)
        np.testing.assert_array_equal(rec.frame.right, frame.right)
    with RecordingFrameSource(old) as frames:
        assert frames.floor is None and len(list(frames)) == 3
    future = tmp_path / "v3.dnrec"
    future.write_bytes(FILE_HEADER.pack(MAGIC, 3, 0, 0) + b"".join(parts[1:]))
    with pytest.raises(
        RecordingError, match=r"format version 3; this dentnav reads versions 1 to 2"
    ):
        RecordingReader(future)


def test_image_codecs_round_trip_and_refuse_bad_payloads():
    from navigation.tracking.record_codec import ImageCodec, decode_image

    rng = np.random.default_rng(9)
    image = rng.integers(0, 31, (48, 64), dtype=np.uint8)  # dark noise ≤ 30
    image[10:13, 20:23] = 250  # a spot
    for name in ("spots", "zlib", "raw"):
        spec, payload = ImageCodec(name).encode("left", image)
        assert spec["nbytes"] == len(bytes(payload))
        np.testing.assert_array_equal(decode_image(spec, bytes(payload)), _stored(image, name))
    spec, payload = ImageCodec("spots", floor=30).encode("left", image)
    assert spec["count"] == 9 and int((image > DEFAULT_FLOOR).sum()) > 9
    assert len(bytes(payload)) < image.nbytes / 10
    with pytest.raises(ValueError, match=r"does not hold the expected"):
        decode_image({**spec, "count": spec["count"] + 1}, payload)
    empty_spec, empty = ImageCodec("spots").encode("left", np.zeros((4, 4), np.uint8))
    assert empty_spec["count"] == 0 and not decode_image(empty_spec, empty).any()
    with pytest.raises(InputError, match=r"image codec: got png"):
        ImageCodec("png")
    with pytest.raises(InputError, match=r"spots floor: got 300"):
        ImageCodec("spots", floor=300)
