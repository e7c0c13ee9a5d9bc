"""``dentnav navigate``: the live navigation station in the browser (issue 15).

Runs the tracking loop and serves a page (``http://HOST:PORT/``) that shows the guidance
figures as text, the marker status, the procedure step, the top / front / lateral / 3-D
views over the CT (WebGL2, three.js), the target bullseye and the depth gauge, updated over
a WebSocket at camera rate (:mod:`navigation.station`).

Sources (``--source``):

- ``sim`` (default): a simulated freehand session (:mod:`navigation.sim.world`): the
  simulated Bumblebee2 at ``--rate`` (48 Hz) renders the handpiece and patient markers
  held by the simulated hand, the tracker runs on every stereo frame.  At start the
  simulated calibration runs (:func:`navigation.sim.calibration.calibrate`: pivots,
  PLM1..3 digitized and registered, about a second), so the guidance goes through the
  *calibrated* chain and the page shows its per-frame uncertainty (± 95 % on lateral and
  depth, the 95 % lateral ellipse on the target view;
  :class:`~navigation.guidance.navigator.Navigator`).  When the hand has drilled and
  retracted a new session starts;
- ``replay FILE.dnrec``: a recording of ``dentnav serve --record``, at its pace; guidance
  when the recording holds its chain (recordings of the simulated scene), no CT views.

``--case DIR``: the sim uses the case's plan (its first implant) and, when the case's CT
series is found, that CT; the page shows the case's next procedure step.  Only the step
label is shown, never patient information.  ``--procedure`` (with ``--case``, sim): the
case's procedure is walked from the page — its operator events go to the case's procedure
session, each step saved as ``dentnav case step`` saves it, and the simulated hands do what
the page asks (:mod:`dentnav.cli._navigate_procedure`; ``--quick``: shorter motions and
windows); once it is complete the freehand navigation runs.

``--mode robot`` (sim only, no ``--case``): the simulated robot-held drilling of
:mod:`robot.sim.closed_loop` (hand-eye calibration, registration with the robot-held tip,
then the 1 kHz loop stepped one camera period per frame); the page shows the supervisor's
state and cause and has HOLD, E-STOP, ACKNOWLEDGE and START buttons wired to the supervisor
(:mod:`dentnav.cli._navigate_robot`, the station's :mod:`navigation.station.control`).

``--host`` defaults to 127.0.0.1; any non-loopback address needs ``--token`` (≥ 16
characters), which the page and the WebSocket then require (``/?token=...``).
``--duration S`` stops after S seconds; ``--json`` prints a summary at the end (frames,
rate, clients, frames sent and dropped).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from dentnav.cli._io import emit_json
from planning.errors import DentnavError, FileAccessError, InputError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--source", nargs="+", default=["sim"], metavar="ARG", help="sim | replay FILE.dnrec"
    )
    parser.add_argument("--case", metavar="DIR", help="case directory (plan, CT, step)")
    parser.add_argument(
        "--mode",
        default="freehand",
        help="freehand | robot (sim: the simulated robot-held drilling)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--port", type=int, default=8765, help="TCP port (default 8765, 0: any)")
    parser.add_argument("--token", default=None, help="access token (needed off loopback)")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    parser.add_argument("--rate", type=float, default=48.0, help="sim camera rate [Hz]")
    parser.add_argument("--stray", type=int, default=0, help="sim: stray reflections per image")
    parser.add_argument("--seed", type=int, default=0, help="sim: seed")
    parser.add_argument(
        "--procedure", action="store_true", help="walk the --case procedure from the page (sim)"
    )
    parser.add_argument("--quick", action="store_true", help="--procedure: shorter windows")
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")


def _check(args: argparse.Namespace) -> None:
    if args.mode not in ("freehand", "robot"):
        raise InputError(field="--mode", value=args.mode, expected="freehand or robot")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(field="--duration", value=args.duration, expected="a positive number")
    if not (math.isfinite(args.rate) and 10 <= args.rate <= 200):
        raise InputError(field="--rate", value=args.rate, expected="10–200 Hz")
    if not 0 <= args.stray <= 50:
        raise InputError(field="--stray", value=args.stray, expected="0–50")
    if not 0 <= args.port <= 65535:
        raise InputError(field="--port", value=args.port, expected="an integer 0–65535")
    kind = args.source[0]
    want = {"sim": 0, "replay": 1}
    if kind not in want:
        raise InputError(field="--source", value=kind, expected="sim or replay FILE.dnrec")
    if len(args.source) - 1 != want[kind]:
        raise InputError(
            field="--source",
            value=" ".join(args.source),
            expected=f"{kind} with {want[kind]} argument(s)",
        )
    if kind == "replay" and not Path(args.source[1]).is_file():
        raise FileAccessError(
            field="replay", value=args.source[1], expected="an existing .dnrec file"
        )
    if kind == "replay" and args.case:
        raise InputError(field="--case", value=args.case, expected="no --case with a replay")
    if args.mode == "robot" and (kind != "sim" or args.case):
        raise InputError(
            field="--mode",
            value="robot",
            expected="--source sim without --case (the robot phantom)",
        )
    from navigation.station.server import check_bind

    check_bind(args.host, args.token)


def _case(path: str) -> tuple[Any, Any | None, str]:
    """(plan, CT volume or None, step label) of a case directory."""
    from planning.case import Case

    d = Path(path)
    if not d.is_dir():
        raise FileAccessError(field="--case", value=path, expected="an existing case directory")
    case = Case.open(d)
    if case.plan is None:
        raise InputError(field="--case", value=path, expected="a case with a plan attached")
    volume = None
    ref = case.ct
    if ref.path:
        p = Path(ref.path)
        p = p if p.is_absolute() else d / p
        if p.exists():
            from planning.dicom import read_dicom_series

            volume = read_dicom_series(p, ref.series_uid or None)
    nxt = case.next_step
    step = "all steps done" if nxt is None else f"case: next step {nxt.number} {nxt.id}"
    return case.plan, volume, step


def _sim(
    args: argparse.Namespace, occlusions: tuple[tuple[float, float, str], ...] = ()
) -> tuple[Any, Any, Any, dict[str, str], str | None]:
    """(source, StationScene, Navigator, roles, step) of the simulated freehand session."""
    import numpy as np

    from navigation.guidance.chain import TransformChain
    from navigation.guidance.navigator import Navigator, UncertaintyInputs
    from navigation.sim.calibration import CalibrationConfig, calibrate
    from navigation.sim.world import SimWorld
    from navigation.station.scene import StationScene
    from planning.phantom import Phantom, make_phantom

    step = None
    phantom = make_phantom()
    if args.case:
        plan, volume, step = _case(args.case)
        phantom = Phantom(phantom.volume if volume is None else volume, plan, phantom.spec)
    world = SimWorld.default(seed=args.seed, phantom=phantom)
    # no marker characterisation: this world has no error model, its markers are their design
    # (the tracker below knows it exactly) — 432 rendered frames at start-up for nothing
    no_char = CalibrationConfig(characterise_markers=False)
    cal = calibrate(world, np.random.default_rng([args.seed, 0xCA1]), no_char)
    imp = world.implant
    chain = TransformChain(imp.T_ct_path, cal.T_ct_patient, cal.T_tool_tip)
    source = FreehandLiveSource(
        world, fps=args.rate, stray=args.stray, seed=args.seed, step=step,
        occlusions=occlusions, chain=chain,
    )  # fmt: skip
    cfg = source.cfg
    inputs = UncertaintyInputs(
        cal.registration.points_ct, cal.fiducial_fle, cal.tool_tip_cov, cal.fiducial_common_ct,
        sigma_px=source.tracker.config.centroid_noise_px, led_tolerance=cfg.led_tolerance_spec,
    )  # fmt: skip
    filters = {"patient": cfg.patient_filter} if cfg.patient_filter is not None else {}
    nav = Navigator(
        chain, float(imp.drill_depth), {r: world.markers[r] for r in ("patient", "tool")},
        source.tracker.rig, filters=filters, uncertainty=inputs, max_age=cfg.max_age,
    )  # fmt: skip
    roles = {r: world.marker_name(r) for r in ("tool", "patient")}
    return source, StationScene(world.phantom.volume, imp), nav, roles, step


def _robot(args: argparse.Namespace) -> tuple[Any, Any, Any, dict[str, str], str | None]:
    """(source, StationScene, Guide, roles, step) of the simulated robot (its own phantom)."""
    from dentnav.cli._navigate_robot import RobotStationSource
    from navigation.station.scene import StationScene

    src = RobotStationSource(rate=args.rate, seed=args.seed)
    try:
        scene = StationScene(src.trial.phantom.volume, src.trial.implant)
    except BaseException:
        src.close()
        raise
    return src, scene, src.guide, src.roles, None


def _guide(chain: Any) -> Any:
    """A Guide from a recording's chain (4×4 in mm, ``planned_depth_mm``), or ``None``."""
    from navigation.guidance.guide import guide_from_mm

    return guide_from_mm(chain, field="replay chain")


def _replay(args: argparse.Namespace) -> tuple[Any, Any, Any, dict[str, str], str | None]:
    from navigation.sim.scene import DEFAULT_ROLES
    from navigation.tracking.replay import RecordingPoseSource

    source = RecordingPoseSource(args.source[1])
    info = source.reader.meta.get("info", {}) or {}
    roles = dict(info.get("roles") or DEFAULT_ROLES)
    roles = {r: roles[r] for r in ("tool", "patient") if r in roles}
    if len(roles) != 2:
        raise InputError(field="replay roles", value=roles, expected="tool and patient roles")
    return source, None, _guide(info.get("chain")), roles, "replay"


class FreehandLiveSource:
    """A simulated freehand session, one tracked camera frame per :meth:`read` (the loop of
    :func:`navigation.sim.freehand.run_session`, stepped live): the hand sees the guidance
    ``latency`` late and acts on it; after it retracts, a new session (next seed) starts.
    ``occlusions``: (start, end, role) windows [s, source clock] where that marker's LEDs
    are all hidden.  ``chain``: the calibrated chain the hand's guidance goes through (default
    the world's truth).  Timestamps run on across sessions.  Simpler than ``run_session``: the jaw
    is still and the bur is not guided by its own osteotomy (no bone compliance), so the
    lateral figures while drilling are larger than the campaign's (median ≈ 0.9 mm)."""

    def __init__(
        self,
        world: Any,
        fps: float = 48.0,
        stray: int = 0,
        seed: int = 0,
        step: str | None = None,
        occlusions: tuple[tuple[float, float, str], ...] = (),
        chain: Any = None,
    ) -> None:
        from navigation.guidance.chain import TransformChain
        from navigation.guidance.guide import Guide
        from navigation.sim.freehand import FreehandConfig

        self.world, self.step, self.occlusions = world, step, tuple(occlusions)
        self.cfg = FreehandConfig(camera_fps=fps, stray=stray)
        imp = world.implant
        self.chain = chain or TransformChain(imp.T_ct_path, world.T_ct_patient, world.T_tool_tip)
        self.guide = Guide(self.chain, float(imp.drill_depth), max_age=self.cfg.max_age)
        self.tracker = world.tracker()
        self.names = {r: world.marker_name(r) for r in ("tool", "patient")}
        self.index, self.t_offset, self.seed = 0, 0.0, int(seed)
        self.last_frame: Any = None  # the stereo pair of the last read (recordings)
        self._start()

    def _start(self) -> None:
        import numpy as np

        from navigation.sim.freehand import NOISE_SPAN, start_pose
        from navigation.sim.hand import HandConfig, SimulatedHand

        rng = np.random.default_rng([self.seed, 0xF4EE])
        cfg, imp = self.cfg, self.world.implant
        self.hand = SimulatedHand(
            start_pose(self.world, rng, cfg), float(imp.drill_depth), HandConfig.randomized(rng),
            rng, cfg.dt, max(cfg.max_time + 1.0, NOISE_SPAN),
        )  # fmt: skip
        self.k = 0

    def read(self) -> Any:
        from navigation.tracking.pose_source import PoseFrame

        cfg, w, hand = self.cfg, self.world, self.hand
        if hand.done or self.k >= math.floor(cfg.max_time * cfg.camera_fps):
            self.t_offset += self.k / cfg.camera_fps
            self.seed += 1
            self._start()
            hand = self.hand
        t_local = self.k / cfg.camera_fps
        t = self.t_offset + t_local
        T_cam_tool = w.T_cam_tool(hand.T_cam_tip(t_local))  # the jaw is still: cam = rest cam
        hidden = {
            role: list(range(w.markers[role].n_leds))
            for start, end, role in self.occlusions
            if start <= t < end
        }
        self.last_frame = w.render(t, {"tool": T_cam_tool}, cfg.stray, hidden or None)
        res = self.tracker.process(self.last_frame)
        poses = res.markers
        patient, tool = poses[self.names["patient"]], poses[self.names["tool"]]
        g = self.guide.update(patient, tool, t + cfg.latency)
        R_cam_path = self.chain.T_cam_path(patient.T_cam_marker) if patient.has_pose else None
        hand.see(t_local, t_local + cfg.latency, g, R_cam_path)
        for _ in range(cfg.substeps):
            hand.step()
        phase = hand.phase.value
        step = f"{self.step} · " if self.step else ""
        pf = PoseFrame(
            t, poses, self.index, None, {"step": f"{step}navigation (simulated freehand): {phase}"}
        )
        self.index += 1
        self.k += 1
        return pf

    def close(self) -> None:
        """Nothing to release."""


def build(args: argparse.Namespace, occlusions: tuple[tuple[float, float, str], ...] = ()) -> Any:
    """The :class:`~navigation.station.server.StationServer` for ``args`` (not started);
    ``occlusions`` (sim only, for tests): :class:`FreehandLiveSource` occlusion windows."""
    try:
        from navigation.station.server import StationServer
        from navigation.station.state import StationState
    except ImportError as exc:
        raise DentnavError(
            f"{exc.name or exc} is not installed; install the extra: pip install 'dentnav[station]'"
        ) from None

    _check(args)
    if getattr(args, "procedure", False):
        from dentnav.cli._navigate_procedure import check

        check(args)
    control = None
    if args.mode == "robot":
        source, scene, guide, roles, step = _robot(args)
        control = source
    elif args.source[0] == "sim":
        source, scene, guide, roles, step = _sim(args, occlusions)
    else:
        source, scene, guide, roles, step = _replay(args)
    procedure = None
    if getattr(args, "procedure", False):
        from dentnav.cli._navigate_procedure import with_procedure

        try:
            source, procedure = with_procedure(args, source)
        except BaseException:
            source.close()
            raise
    state = StationState(roles, guide)
    if procedure is not None:  # navigation on the page's registration once it is complete
        from dentnav.cli._navigate_procedure import guide_on_completion

        procedure.on_step = guide_on_completion(state, procedure.case)
    try:
        return StationServer(
            state,
            source,
            None if scene is None else scene.message_body(),
            host=args.host,
            port=args.port,
            token=args.token,
            paced=True,
            duration=args.duration,
            step=step,
            source_name=args.source[0],
            mode=args.mode,
            procedure=procedure,
            control=control,
        )
    except BaseException:
        source.close()
        raise


def run(args: argparse.Namespace) -> int:
    server = build(args)
    t0 = time.monotonic()
    try:
        host, port = server.start()
        shown = f"http://{host}:{port}/" + ("?token=…" if args.token else "")
        print(f"dentnav navigate: station on {shown} (Ctrl-C to stop)", file=sys.stderr)
        server.wait(None)
    except KeyboardInterrupt:
        print("dentnav navigate: interrupted", file=sys.stderr)
    finally:
        server.close()
    elapsed = time.monotonic() - t0
    if server.error is not None:
        err = server.error
        if isinstance(err, DentnavError):
            raise err
        print(f"dentnav navigate: tracking loop stopped: {err}", file=sys.stderr)
    st = server.stats
    if args.json:
        emit_json(
            {
                "frames": st.frames,
                "duration_s": elapsed,
                "rate_hz": st.frames / elapsed if elapsed > 0 else None,
                "host": server.address[0],
                "port": server.address[1],
                "clients_accepted": st.clients_accepted,
                "frames_sent": st.sent,
                "frames_dropped": st.dropped,
                "mode": args.mode,
                "commands": len(server.commands),
            }
        )
    return 1 if server.error is not None else 0
