"""``kw_mocap_node``: replays motion-capture files (Vicon CSV exports, C3D) on ``mocap/planar``
and ``mocap/joint_states``, and estimates the walker's parameters over the replayed data
(``mocap/estimate``).

Parameters: the table ``PARAMETERS`` below (docs/reference.md lists it); each is validated when
set, and a refused value keeps the old one and says why. A ``file`` set at run time is read,
fitted to the skeleton map and differentiated inside the set-parameters call, so a file that
cannot be read or a map that does not fit it is refused with the reason (file, line, column;
or the missing markers with the closest present), where ``ros2 param set`` or ``kw_bringup``
shows it.

Every frame of a pass is published exactly once, in order, on both topics (QoS: reliable,
keep last 1000, see kw_contract.topics); ``header.stamp`` is the pass's start plus the frame's
time. At the end of a pass the node logs the count of frames and the trial's report (gaps,
frame numbers absent from the file, a dropped truncated row) and publishes them on
``/diagnostics`` (status ``kw_mocap_node: replay``); a file that fails is published there at
level ERROR. The walker's frames go on ``/tf`` at every frame with no link missing (and its
static ones on ``/tf_static`` at each pass's start), and its markers on ``walker/markers`` at
``marker_rate`` Hz of capture time and at each change of the stance pair, built as the simulator
builds them (:mod:`kw_contract.frames`, :mod:`kw_contract.frame_msgs`), with the default preset's
lengths and the ``slope`` the file was loaded with. A file from the start-up ``file`` parameter or the watch folder that cannot be
replayed is logged with the reason and skipped; the node keeps running, unless
``exit_when_done`` is set: then it exits 1 with the reason, or 0 once its last pass is done. The
service works on the last file loaded; its interval is given in the capture time of the
published stamps.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import replace
from typing import Any, Optional, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter

from kw_contract import frame_msgs, frames
from kw_contract.joints import JOINT_NAMES, LegPair, joint_velocities
from kw_contract import topics
from kw_contract.node_support import NodeFinished, Param, add_parameter_callbacks, declare_all, spin_node
from kw_contract.qos import qos
from kw_mocap_node.estimation import THESIS_FIXED_B1, THESIS_FIXED_MS, estimate, swing_samples
from kw_mocap_node.kinematics import DEFAULT_CUTOFF_HZ, DEFAULT_SLOPE, joint_angles, stance_foot_places
from kw_mocap_node.planar import SkeletonMap, SkeletonMapError, load_skeleton_map
from kw_mocap_node.trial import Trial, load_trial, resolve_map, without_defaults
from kw_mocap_node.vicon import ViconFormatError
from kw_walker import PRESETS

NODE_NAME = "kw_mocap_node"
FRAME_ID = "mocap_sagittal"
ACK_WAIT_S = 10.0
"""With ``exit_when_done``, how long the node waits for its subscribers to acknowledge the last frames."""
LOAD_ERRORS = (ViconFormatError, SkeletonMapError, ValueError, OSError, KeyError)
TICK_S = 0.002
"""Replay timer period; each tick publishes the frames that are due."""
BATCH = 50
"""At most this many frames per tick when replaying as fast as possible (keeps the service responsive)."""
WATCH_S = 0.25
"""Watch-folder poll period."""


PARAMETERS = (
    Param("file", "", "Vicon CSV export or C3D file to replay (empty: none); setting it reads the file at once "
          "(refused with the reason if it cannot be replayed) and starts it"),
    Param("watch_folder", "", "folder whose new *.csv and *.c3d files are replayed in order of appearance (empty: none)"),
    Param("rate_factor", 1.0, "1: the recorded rate, k: k times faster, 0: as fast as possible", limits=(0.0, 1e6)),
    Param("skeleton_map", "", "skeleton map YAML (empty: the default marker layout)"),
    Param("cutoff", DEFAULT_CUTOFF_HZ, "low-pass cutoff of the derivatives of files loaded from then on, Hz (0: none)",
          limits=(0.0, 1e6)),
    Param("slope", DEFAULT_SLOPE, "ramp angle of the trial, rad, for the heel-strike detection of files loaded from "
          "then on (default: the model's default preset's; kw_estimate's --slope)", limits=(0.0, 0.5)),
    Param("loop", False, "start the file again at its end"),
    Param("allow_nonfinite", False, "read inf and nan words in a CSV's data as values (default: refuse the file)"),
    Param("drop_truncated_row", False, "drop a truncated last row of a CSV (a file cut off mid-write) instead of "
          "refusing the file"),
    Param("exit_when_done", False, "exit once the last pass ends (code 0), or when a file cannot be replayed "
          "(code 1, with the reason): for scripted replays such as kw_bringup mocap-replay"),
    Param("marker_rate", 10.0, "walker/markers per second of capture time, Hz (and at each change of stance)",
          limits=(0.1, 1000.0)),
)
GEOMETRY = frames.Geometry.of(PRESETS["default"])
"""The lengths and masses the frames and markers are drawn with (the slope is each file's)."""


class MocapNode(Node):
    """Replay of Vicon exports and the estimation service (see the module docstring)."""

    def __init__(self) -> None:
        """Declare the parameters, publishers, service and timers; load ``file`` if given."""
        super().__init__(NODE_NAME)
        from kw_msgs.msg import PlanarKinematics
        from kw_msgs.srv import EstimateParameters
        from sensor_msgs.msg import JointState
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import MarkerArray

        self._PlanarKinematics, self._JointState = PlanarKinematics, JointState
        declare_all(self, PARAMETERS)

        self._smap = resolve_map(self.get_parameter("skeleton_map").value)
        self._pub_planar = self.create_publisher(PlanarKinematics, topics.MOCAP_PLANAR.name, qos(topics.MOCAP_PLANAR))
        self._pub_joints = self.create_publisher(JointState, topics.MOCAP_JOINT_STATES.name,
                                                 qos(topics.MOCAP_JOINT_STATES))
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos(topics.DIAGNOSTICS))
        self._pub_tf = self.create_publisher(TFMessage, topics.TF.name, qos(topics.TF))
        self._pub_tf_static = self.create_publisher(TFMessage, topics.TF_STATIC.name, qos(topics.TF_STATIC))
        self._pub_markers = self.create_publisher(MarkerArray, topics.WALKER_MARKERS.name, qos(topics.WALKER_MARKERS))
        self.create_service(EstimateParameters, topics.MOCAP_ESTIMATE, self._on_estimate)

        self._trial: Optional[Trial] = None   # the file being (or last) replayed
        self._playing = False
        self._queue: list[str | Trial] = []   # files waiting to be replayed (a Trial: read and checked already)
        self._checked: Optional[Trial] = None  # the file the set-parameters call just read
        self._next = 0                        # next frame of the current pass
        self._start_wall = 0.0                # monotonic time of the pass's first frame
        self._start_stamp = 0                 # node clock (ns) at the pass's start
        self._published = 0
        self._geometry = GEOMETRY
        self._positions = np.empty((0, 4))    # the file's joint positions per frame
        self._steps = np.empty(0, dtype=np.int64)  # the step per frame (changes of stance before it)
        self._foot_places = np.empty(0)       # the stance foot's place down the slope per frame
        self._trail = frames.FootprintTrail()
        self._marker_times = frames.Decimator(self.get_parameter("marker_rate").value)
        self._tf_msg: Optional[TFMessage] = None
        self._seen: dict[str, tuple[int, int]] = {}   # watch folder: file -> (size, mtime_ns) once taken
        self._pending: dict[str, tuple[int, int]] = {}  # watch folder: size/mtime at the last poll
        self._timer = self.create_timer(TICK_S, self._tick)
        self._watch_timer = self.create_timer(WATCH_S, self._poll_folder)
        if self.get_parameter("file").value:
            self._queue.append(self.get_parameter("file").value)
        add_parameter_callbacks(self, PARAMETERS, self._check, self._apply)

    # --- parameters ---------------------------------------------------------------------------

    def _load(self, path: str, smap: SkeletonMap, cutoff: float, slope: float) -> Trial:
        """Read, fit and differentiate a file with the reader options in effect (raises LOAD_ERRORS)."""
        options = without_defaults(allow_nonfinite=self.get_parameter("allow_nonfinite").value,
                                   drop_truncated_last_row=self.get_parameter("drop_truncated_row").value)
        trial = load_trial(path, smap, cutoff=cutoff or None, slope=slope, **options)
        if len(trial.kin) == 0:
            raise ValueError(f"{path}: no frames")
        return trial

    def _check(self, params: Sequence[Parameter]) -> Optional[str]:
        """The reason a change is refused (the old value stays), or None; a file is read here."""
        self._checked = None
        for p in params:
            v = p.value
            reason = None
            if p.name in ("rate_factor", "cutoff"):
                if not isinstance(v, float) or not math.isfinite(v) or v < 0:
                    reason = f"parameter {p.name}: expected a finite number >= 0, got {v!r}"
            elif p.name == "slope":
                if not isinstance(v, float) or not 0.0 <= v <= 0.5:
                    reason = f"parameter slope: expected a ramp angle in [0, 0.5] rad, got {v!r}"
            elif p.name == "file" and v and not os.path.isfile(v):
                reason = f"parameter file: {v!r} is not a readable file"
            elif p.name == "file" and v:
                # The map, cutoff and slope of this same call count; otherwise the ones in effect.
                given = {q.name: q.value for q in params}
                try:
                    smap = resolve_map(given["skeleton_map"]) if "skeleton_map" in given else self._smap
                    self._checked = self._load(v, smap, given.get("cutoff", self.get_parameter("cutoff").value),
                                               given.get("slope", self.get_parameter("slope").value))
                except LOAD_ERRORS as exc:
                    reason = f"parameter file: cannot replay {v}: {exc}"
            elif p.name == "watch_folder" and v and not os.path.isdir(v):
                reason = f"parameter watch_folder: {v!r} is not a folder"
            elif p.name == "skeleton_map" and v:
                try:
                    load_skeleton_map(v)
                except (SkeletonMapError, OSError, InvalidParameterTypeException, InvalidParameterValueException) as exc:
                    reason = f"parameter skeleton_map: {exc}"
            if reason:
                return reason
        return None

    def _apply(self, params: Sequence[Parameter]) -> None:
        """Apply a change once its values are in place: the map, a new file, the replay's pace."""
        for p in params:
            if p.name == "skeleton_map":
                self._smap = resolve_map(p.value)
            elif p.name == "file" and p.value:
                self._queue.insert(0, self._checked or p.value)
                self._playing = False  # stop the current pass, start the new file
            elif p.name == "rate_factor" and self._playing:
                self._restart_clock()
            elif p.name == "marker_rate":
                self._marker_times.restart(p.value)

    # --- replay -------------------------------------------------------------------------------

    def _restart_clock(self) -> None:
        """Keep the published stamps, pace the remaining frames from now at the new factor."""
        kin = self._trial.kin
        k = self.get_parameter("rate_factor").value
        t_next = float(kin.time[min(self._next, len(kin) - 1)] - kin.time[0])
        self._start_wall = time.monotonic() - (t_next / k if k > 0 else 0.0)

    def _begin(self, item: str | Trial) -> None:
        """Start replaying a file (read now unless the parameter call read it already)."""
        if isinstance(item, Trial):
            trial = item
        else:
            try:
                trial = self._load(item, self._smap, self.get_parameter("cutoff").value,
                                   self.get_parameter("slope").value)
            except LOAD_ERRORS as exc:
                self._failed(item, exc)
                return
        self._trial = trial
        self._playing = True
        self._geometry = replace(GEOMETRY, slope=trial.kin.slope)
        self._positions = joint_angles(trial.kin)
        self._steps, self._foot_places = stance_foot_places(trial.kin, self._geometry)
        self._start_pass()
        self.get_logger().info(
            f"replaying {trial.path}: {len(trial.kin)} frames at {trial.kin.rate:g} Hz, plane rotation "
            f"{trial.kin.plane_rotation:.4f} rad, {len(trial.kin.events)} events")

    def _failed(self, path: str, exc: Exception) -> None:
        """A file that cannot be replayed: logged, on /diagnostics, and the end of a scripted run."""
        reason = f"cannot replay {path}: {exc}"
        self.get_logger().error(reason)
        self._publish_status(DiagnosticStatus.ERROR, reason, {"file": path, "frames": "0", "published": "0"})
        if self.get_parameter("exit_when_done").value:
            self._wait_for_acks()
            raise NodeFinished(1, reason)

    def _wait_for_acks(self) -> None:
        """Before exiting: every subscriber has every frame and status (reliable), or ACK_WAIT passed."""
        for pub in (self._pub_planar, self._pub_joints, self._pub_diagnostics, self._pub_tf, self._pub_tf_static,
                    self._pub_markers):
            if not pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S)):
                self.get_logger().warning(f"{pub.topic_name}: not every subscriber acknowledged within {ACK_WAIT_S:g} s")

    def _publish_status(self, level: bytes, message: str, values: dict[str, str]) -> None:
        status = DiagnosticStatus(level=level, name=topics.MOCAP_REPLAY_STATUS, message=message,
                                  hardware_id=FRAME_ID, values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._pub_diagnostics.publish(array)

    def _start_pass(self) -> None:
        self._next = 0
        self._published = 0
        self._start_wall = time.monotonic()
        self._start_stamp = self.get_clock().now().nanoseconds
        self._trail = frames.FootprintTrail()
        self._marker_times.restart()
        self._pub_tf_static.publish(frame_msgs.tf_message(frames.static_transforms(self._geometry),
                                                          self.get_clock().now().to_msg()))

    def _tick(self) -> None:
        if not self._playing:
            if self._queue:
                self._begin(self._queue.pop(0))
            return
        kin = self._trial.kin
        k = self.get_parameter("rate_factor").value
        n = len(kin)
        if k > 0:
            elapsed = (time.monotonic() - self._start_wall) * k
            due = int(np.searchsorted(kin.time - kin.time[0], elapsed, side="right"))
        else:
            due = self._next + BATCH
        stop = min(due, n)
        for i in range(self._next, stop):
            self._publish(i)
        self._next = max(self._next, stop)
        if self._next >= n:
            self._finish()

    def _publish(self, i: int) -> None:
        kin = self._trial.kin
        stamp_ns = self._start_stamp + int(round((kin.time[i] - kin.time[0]) * 1e9))
        msg = self._PlanarKinematics()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = FRAME_ID
        msg.frame_index = int(kin.frame[i])
        msg.source = self._trial.path
        msg.q = kin.q[i].astype(float)
        msg.dq = kin.dq[i].astype(float)
        msg.ddq = kin.ddq[i].astype(float)
        msg.plane_rotation = float(kin.plane_rotation)
        js = self._JointState()
        js.header = msg.header
        js.name = list(JOINT_NAMES)
        stance = LegPair(int(kin.stance[i]))
        positions = [float(x) for x in self._positions[i]]
        js.position = positions
        js.velocity = [float(x) for x in joint_velocities(kin.model_dq[i], stance)]
        self._pub_planar.publish(msg)
        self._pub_joints.publish(js)
        self._publish_frames(i, positions, stance, msg.header.stamp)
        self._published += 1

    def _publish_frames(self, i: int, positions: list[float], stance: LegPair, stamp: Any) -> None:
        """/tf of frame ``i`` (none with a link missing: tf refuses NaN), and the markers when due."""
        if not all(map(math.isfinite, positions)):
            return
        place = float(self._foot_places[i])
        transforms = frames.moving_transforms(self._geometry, positions, stance, place)
        self._tf_msg = frame_msgs.tf_message(transforms, stamp, self._tf_msg)
        self._pub_tf.publish(self._tf_msg)
        changed = self._trail.update(int(self._steps[i]), stance, place)
        t = float(self._trial.kin.time[i] - self._trial.kin.time[0])
        if self._marker_times.due(t, force=changed):
            self._pub_markers.publish(frame_msgs.markers(self._geometry, self._trail.footprints, stamp))

    def _finish(self) -> None:
        trial = self._trial
        kin = trial.kin
        nan_frames = int(np.isnan(kin.q[:, :4]).any(axis=1).sum())
        report = "; ".join(trial.report) if trial.report else "none"
        message = (f"finished {trial.path}: {self._published} of {len(kin)} frames published (frames "
                   f"{int(kin.frame[0])}-{int(kin.frame[-1])}), {nan_frames} frames with a link missing; report: {report}")
        self.get_logger().info(message)
        self._publish_status(DiagnosticStatus.WARN if trial.report else DiagnosticStatus.OK, message, {
            "file": trial.path, "frames": str(len(kin)), "published": str(self._published),
            "first_frame": str(int(kin.frame[0])), "last_frame": str(int(kin.frame[-1])),
            "frames_with_a_link_missing": str(nan_frames), "report": report})
        if self.get_parameter("loop").value and not self._queue:
            self._start_pass()
            return
        self._playing = False  # the file stays loaded for the service
        if self.get_parameter("exit_when_done").value and not self._queue:
            self._wait_for_acks()
            raise NodeFinished(0, f"replayed {trial.path}: {self._published} frames")

    # --- watch folder -------------------------------------------------------------------------

    def _poll_folder(self) -> None:
        folder = self.get_parameter("watch_folder").value
        if not folder:
            return
        try:
            entries = [(e.stat().st_mtime_ns, e.name, e.path, e.stat().st_size) for e in os.scandir(folder)
                       if e.is_file() and e.name.lower().endswith((".csv", ".c3d"))]
        except OSError as exc:
            self.get_logger().error(f"watch_folder {folder}: {exc}")
            return
        for mtime, _name, path, size in sorted(entries):
            sig = (size, mtime)
            if self._seen.get(path) == sig:
                continue
            # Take a file once it stopped changing between two polls (the writer is done).
            if self._pending.get(path) == sig:
                self._seen[path] = sig
                del self._pending[path]
                self._queue.append(path)
            else:
                self._pending[path] = sig

    # --- service ------------------------------------------------------------------------------

    def _on_estimate(self, request: Any, response: Any) -> Any:
        trial = self._trial
        response.success = False
        if trial is None:
            response.message = "no export loaded yet"
            return response
        method = request.method or "llse"  # an unknown one is refused by estimate(), naming the choices
        ms = request.fixed_ms or THESIS_FIXED_MS
        b1 = request.fixed_b1 or THESIS_FIXED_B1
        kin = trial.kin
        t0 = kin.time[0]

        def to_trial_time(stamp: Any, default: float) -> float:
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            return default if ns == 0 else t0 + (ns - self._start_stamp) * 1e-9

        interval = (to_trial_time(request.start, -math.inf), to_trial_time(request.end, math.inf))
        try:
            samples = swing_samples(kin, margin=0.02, interval=interval)
            if not samples:
                raise ValueError(f"no swing phase inside the interval {interval[0] - t0:.3f}..{interval[1] - t0:.3f} s of {trial.path}")
            est = estimate(method, samples, kin.rate, ms=ms, b1=b1)
        except (ValueError, np.linalg.LinAlgError) as exc:
            response.message = f"estimation failed: {exc}"
            return response
        response.success = True
        response.message = f"{trial.path}: " + est.summary()
        response.parameter_names = list(est.names)
        response.parameters = [float(x) for x in est.parameters]
        response.residual = float(est.residual)
        response.condition_number = float(est.condition_number) if math.isfinite(est.condition_number) else float("inf")
        response.singular_values = [float(x) for x in est.singular_values]
        response.samples = int(est.samples)
        return response


def main(args: Optional[list[str]] = None) -> int:
    """Run the node until SIGINT or external shutdown (exit 0); a bad start-up parameter exits 2."""
    return spin_node(MocapNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
