"""kw_sim_node: the kneed walker simulated live on ROS 2.

The node owns a :class:`kw_walker.Walker` and maps it onto ROS: it advances the
walker in step with the wall clock (times ``real_time_factor``; 0 means as fast as possible),
publishes samples of the integrator's dense output at the exact publish times (every
1/``publish_rate`` s of simulation time), each event at its exact time, and the switch
transitions the robot's board would report. In ``clutch`` knee mode it takes the clutches from
``board/clutch_state``. Topics, QoS and services: kw_contract.topics, docs/architecture.md; the clutch rules:
docs/model.md.

The walker lives on a thread of its own (:class:`kw_sim_node.pacing.PacedLoop`), which ticks
with the wall clock; the executor's callbacks (services, parameters, clutch states) hand it their
work, so the walker is touched on that thread only and needs no lock.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import partial
from typing import Callable, Optional, Sequence, TypeVar, Union

from kw_msgs.msg import ClutchState, GaitEvent, SwitchEvent, WalkerState as WalkerStateMsg
from kw_msgs.srv import SetWalkerState, StepWalker
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from kw_contract import frame_msgs, frames, topics as T
from kw_contract.node_support import Inbox, Param, add_parameter_callbacks, declare_all, spin_node
from kw_contract.qos import qos
from kw_sim_node import messages
from kw_sim_node.pacing import (
    FAST_CHUNK, MAX_CATCH_UP_CLUTCH, PacedLoop, PublishGrid, RealTimeClock, SamplePoint, catch_up_limit, timeline,
)
from kw_sim_node.urdf import walker_urdf
from kw_walker import (
    INTEGRATORS, KNEE_MODES, MODELS, SCUFF_POLICIES, Event, EventType, FlatTerrain, LegPair, Phase, ProfileTerrain,
    RandomTerrain, SimConfig, Terrain, Walker, WalkerParams, WalkerState, default_state, load_params, preset,
)

NODE_NAME = "kw_sim_node"
MODEL_PARAMETERS = ("a1", "b1", "a2", "b2", "mH", "mt", "ms", "g", "slope")
TERRAINS = ("flat", "random", "file")
PAIRS = ("inner", "outer")
# A board/clutch_state that reaches the simulator this long (s) after the board applied it is
# logged: the walker takes it late, as the robot would not (its clutches act at once).
CLUTCH_STATE_LATE = 0.02
# In clutch mode the robot, set down on its stance foot, is held this long at most (wall s) for the
# board to answer the landing: an armed controller releases the swing pair within milliseconds, so
# the first swing starts free, as the model's does; a disarmed one never answers.
SET_DOWN_HOLD = 0.5

Request = TypeVar("Request")
Response = TypeVar("Response")

PARAMETERS = (
    Param("params_file", "", "YAML file with the model parameters (keys a1 b1 a2 b2 mH mt ms g slope); "
          "empty: the preset", read_only=True),
    Param("preset", "default", "model parameters when no file is given", choices=("default", "thesis"), read_only=True),
    Param("model", "kneed", "kneed, or compass (knee always locked)", choices=MODELS, read_only=True),
    Param("integrator", "accurate", "accurate (DOP853, exact events) or thesis (Euler 1e-3 s)",
          choices=INTEGRATORS, read_only=True),
    Param("scuff", "ignore", "foot scuffing: ignore, or fall (the swing foot through the ground is a fall)",
          choices=SCUFF_POLICIES),
    Param("knee_mode", "passive", "passive (knees lock at knee strike) or clutch (from board/clutch_state)",
          choices=KNEE_MODES),
    Param("publish_rate", 1000.0, "samples per second of simulation time, Hz", limits=(1.0, 10000.0)),
    Param("real_time_factor", 1.0, "simulation time per wall time; 0: as fast as possible", limits=(0.0, 1000.0)),
    Param("publish_clock", True, "publish the simulation time on /clock"),
    Param("tf_rate", 100.0, "/tf per second of simulation time, Hz: on the first sample at or after each "
          "1/tf_rate s (every sample when at least publish_rate), and on the first sample of each step",
          limits=(1.0, 10000.0)),
    Param("marker_rate", 10.0, "walker/markers per second of simulation time, Hz: picked from the samples as /tf "
          "is (and on the first sample of each step)", limits=(0.1, 1000.0)),
    Param("terrain", "flat", "footstep heights: flat, random (normal, terrain_roughness), file (terrain_file)",
          choices=TERRAINS, read_only=True),
    Param("terrain_roughness", 0.0, "standard deviation of the random footstep heights, m", limits=(0.0, 0.1),
          read_only=True),
    Param("terrain_seed", 0, "seed of the random terrain", limits=(0, 2**31 - 1), read_only=True),
    Param("terrain_file", "", "footstep heights, one per line, m (terrain: file)", read_only=True),
    Param("initial_state", [0.0], "q1 q2 q3 dq1 dq2 dq3 (rad, rad/s) just after heel strike, the state of the "
          "start and of walker/reset; [0.0] (one value): the fixed point"),
    # The outer pair stands first, so that the inner pair swings first: the order of the
    # controller's cycle (inside kneestrike, inside heelstrike, ...).
    Param("initial_stance", "outer", "the leg pair standing at the start", choices=PAIRS, read_only=True),
    Param("auto_reset", False, "after a fall, reset to initial_state"),
    Param("auto_reset_delay", 1.0, "wall time from a fall to the automatic reset, s", limits=(0.0, 60.0)),
    Param("max_step_request", 10000, "most heel strikes one walker/step request may ask for",
          limits=(1, 1_000_000)),
)


@dataclass
class _StepRequest:
    """A /walker/step request being walked: its goal step index, and its answer once done."""

    goal: int
    # (success, message, step index, simulation time) when the request ends.
    done: Future


class SimNode(Node):
    """The walker, advanced with the wall clock and published."""

    def __init__(self) -> None:
        """Declare the parameters, build the walker at its start state, create topics and services."""
        super().__init__(NODE_NAME)
        declare_all(self, PARAMETERS)
        base = self._base_params()
        for name in MODEL_PARAMETERS:
            self.declare_parameter(name, float(getattr(base, name)), Param(
                name, 0.0, f"model parameter {name} (Table 3.1; overrides the file or preset)", read_only=True).descriptor())
        self.params = WalkerParams(**{name: self.get_parameter(name).value for name in MODEL_PARAMETERS}).validated(
            model=self._value("model"), source=f"node {NODE_NAME}")
        self.config = SimConfig(model=self._value("model"), integrator=self._value("integrator"),
                                scuff=self._value("scuff"), knee_mode=self._value("knee_mode"))
        self.walker = Walker(self.params, self.config, self._initial_state(self._value("initial_state")),
                             stance=self._stance(), terrain=self._terrain())

        self.pub_joints = self.create_publisher(JointState, T.JOINT_STATES.name, qos(T.JOINT_STATES))
        self.pub_state = self.create_publisher(WalkerStateMsg, T.WALKER_STATE.name, qos(T.WALKER_STATE))
        self.pub_events = self.create_publisher(GaitEvent, T.WALKER_EVENTS.name, qos(T.WALKER_EVENTS))
        self.pub_switches = self.create_publisher(SwitchEvent, T.BOARD_SWITCHES.name, qos(T.BOARD_SWITCHES))
        self.pub_clock = self.create_publisher(Clock, T.CLOCK.name, qos(T.CLOCK))
        self.pub_description = self.create_publisher(String, T.ROBOT_DESCRIPTION.name, qos(T.ROBOT_DESCRIPTION))
        self.pub_description.publish(String(data=walker_urdf(self.params)))
        # The walker's frames: the static ones once (transient local), the moving ones on samples.
        self.geometry = frames.Geometry.of(self.params)
        self.pub_tf = self.create_publisher(TFMessage, T.TF.name, qos(T.TF))
        self.pub_tf_static = self.create_publisher(TFMessage, T.TF_STATIC.name, qos(T.TF_STATIC))
        self.pub_markers = self.create_publisher(MarkerArray, T.WALKER_MARKERS.name, qos(T.WALKER_MARKERS))
        self.pub_tf_static.publish(frame_msgs.tf_message(frames.static_transforms(self.geometry),
                                                         messages.stamp(self.walker.time)))
        self._tf_times = frames.Decimator(self._value("tf_rate"))
        self._marker_times = frames.Decimator(self._value("marker_rate"))
        self._tf_step: Optional[int] = None  # the step of the last /tf: a new one is published at once
        self._trail = frames.FootprintTrail()
        self._tf_msg: Optional[TFMessage] = None
        # The per-sample messages, each built at its first sample and then filled in place.
        self._joints_msg: Optional[JointState] = None
        self._state_msg: Optional[WalkerStateMsg] = None
        self._clock_msg = Clock()
        # The walker's thread (started last), which the callbacks below hand their work to. Not an
        # executor timer: each wake-up of rclpy's executor costs more CPU than a tick's work.
        self._loop = PacedLoop(self._tick, self._tick_period(), self._on_loop_error, name=f"{NODE_NAME}-walk")
        self._loop_error: Optional[Exception] = None
        self._loop_failed = self.create_guard_condition(self._raise_loop_error)
        # A step request's answer goes back to the executor, where its coroutine waits.
        self._answers: Inbox[tuple[Future, tuple]] = Inbox(self, lambda answer: answer[0].set_result(answer[1]))
        self.create_subscription(ClutchState, T.BOARD_CLUTCH_STATE.name,
                                 lambda msg: self._loop.post(partial(self._on_clutch_state, msg)),
                                 qos(T.BOARD_CLUTCH_STATE))
        self.create_service(Trigger, T.WALKER_RESET, self._on_loop(self._srv_reset))
        self.create_service(SetWalkerState, T.WALKER_SET_STATE, self._on_loop(self._srv_set_state))
        self.create_service(Trigger, T.WALKER_PAUSE, self._on_loop(self._srv_pause))
        self.create_service(Trigger, T.WALKER_RESUME, self._on_loop(self._srv_resume))
        # A coroutine callback holds its callback group until it returns: in the node's default
        # (mutually exclusive) group a waiting step request would hold up the other callbacks,
        # among them the inbox that brings its answer.
        self.create_service(StepWalker, T.WALKER_STEP, self._srv_step, callback_group=ReentrantCallbackGroup())
        add_parameter_callbacks(self, PARAMETERS, lambda ps: self._loop.call(partial(self._check_parameters, ps)),
                                lambda ps: self._loop.call(partial(self._apply_parameters, ps)))

        self.switch_sequence = 0
        self._clutch_known = False
        self._held_until: Optional[float] = None  # set down in clutch mode, held until then (monotonic s)
        # In clutch mode the robot is held until the board has said which clutches are engaged.
        self.clock = RealTimeClock(paused=self.config.knee_mode == "clutch")
        if self.clock.paused:
            self.get_logger().info("clutch knees: waiting for the first board/clutch_state before walking")
        self._restart_sampling()
        self._fall_wall_time: Optional[float] = None
        self._stepping: Optional[_StepRequest] = None
        self.get_logger().info(
            f"walking from {self._describe_state()} ({self.config.model}, {self.config.integrator} integrator, "
            f"{self.config.knee_mode} knees, {self._value('publish_rate'):g} Hz, "
            f"real-time factor {self._value('real_time_factor'):g})")
        self._loop.start()

    def close(self) -> None:
        """Stop walking (spin_node calls this before destroying the node)."""
        self._loop.stop()

    def _on_loop(self, callback: Callable[[Request, Response], Response]) -> Callable[[Request, Response], Response]:
        """A service callback that runs ``callback`` on the walker's thread and answers with its response."""
        return lambda request, response: self._loop.call(partial(callback, request, response))

    def _on_loop_error(self, error: Exception) -> None:
        # At shutdown the loop's next publish fails on the closed context: that is the normal end.
        if self.context.ok():
            self._loop_error = error
            self._loop_failed.trigger()

    def _raise_loop_error(self) -> None:
        """The walker's thread failed: end the node with its error, as an executor callback's would."""
        raise self._loop_error

    # -- parameters ------------------------------------------------------------------------------
    def _value(self, name: str):
        return self.get_parameter(name).value

    def _base_params(self) -> WalkerParams:
        path = self._value("params_file")
        return load_params(path, model=self._value("model")) if path else preset(self._value("preset"))

    def _terrain(self) -> Terrain:
        kind = self._value("terrain")
        if kind == "random":
            return RandomTerrain(sigma=self._value("terrain_roughness"), seed=self._value("terrain_seed"))
        if kind == "file":
            path = self._value("terrain_file")
            if not path:
                raise ValueError("parameter terrain_file: a file is needed with terrain: file")
            return ProfileTerrain.load(path)
        return FlatTerrain()

    def _stance(self) -> LegPair:
        return LegPair[self._value("initial_stance").upper()]

    @property
    def fixed_point(self) -> WalkerState:
        """The walker's period-one gait, found when first asked for (then cached): a walker given
        six numbers to start from needs none. GaitNotFound (a ValueError) names what was tried."""
        return default_state(self.params, self.config)

    def _initial_state(self, values) -> WalkerState:
        """The state of parameter initial_state: the fixed point for one value, else 6 numbers."""
        values = list(values)
        if len(values) == 1:
            return self.fixed_point
        if len(values) != 6:
            raise ValueError(f"parameter initial_state: expected 6 numbers (q1 q2 q3 dq1 dq2 dq3) or one, got {len(values)}")
        return WalkerState(tuple(values[:3]), tuple(values[3:]))

    def _check_parameters(self, parameters: Sequence[Parameter]) -> Optional[str]:
        """The reason a run-time change is refused (the node then stays as it was), or None."""
        for parameter in parameters:
            if parameter.name == "initial_state":
                try:
                    self.walker.validate_state(self._initial_state(parameter.value))
                except ValueError as error:
                    return f"parameter initial_state: {error}"
        return None

    def _apply_parameters(self, parameters: Sequence[Parameter]) -> None:
        """Apply a change once its values are in place: the walker's config, the pacing."""
        names = {parameter.name for parameter in parameters}
        for name in names & {"scuff", "knee_mode"}:
            self.config = replace(self.config, **{name: self._value(name)})
            self.walker.config = self.config
        if names & {"publish_rate", "real_time_factor"}:
            self._restart_sampling()
            self._loop.set_period(self._tick_period())
        if "tf_rate" in names:
            self._tf_times.restart(self._value("tf_rate"))
        if "marker_rate" in names:
            self._marker_times.restart(self._value("marker_rate"))

    def _tick_period(self) -> float:
        rate = self._value("publish_rate")
        return 0.001 if self._value("real_time_factor") == 0 else min(1.0 / rate, 0.01)

    # -- the simulation loop -----------------------------------------------------------------------
    def _restart_sampling(self) -> None:
        """Publish from the walker's current time on, on a fresh grid and a fresh wall-clock anchor."""
        self.grid = PublishGrid(self._value("publish_rate"), self.walker.time)
        self.clock.rebase(self.walker.time)

    def _tick(self) -> Optional[float]:
        """Walk on as far as the wall clock says; return when the next sample is due (monotonic s)
        if walking in real time, so that the loop ticks then (:class:`PacedLoop`)."""
        if self._stepping is not None:
            self._step_on()
            return None
        if self._held_until is not None and time.monotonic() >= self._held_until:
            self._let_go(f"no answer to the set-down within {SET_DOWN_HOLD:g} s")
        if self.clock.paused:
            return None
        now = self.walker.time
        factor = self._value("real_time_factor")
        target = self.clock.target(now, factor, catch_up_limit(self.config.knee_mode))
        if target > now:
            self._advance(target)
        self._maybe_auto_reset()
        return self.clock.wall_time(self.grid.next_time, factor) if factor > 0 else None

    def _advance(self, target: float, heel_strikes: int = -1) -> list[Event]:
        """Advance to ``target`` (or by ``heel_strikes``), publishing samples and events in time order."""
        start = self.walker.time
        events = self.walker.advance(target) if heel_strikes < 0 else self.walker.run_steps(heel_strikes, target)
        publish_clock = self._value("publish_clock")
        for item in timeline(self.walker, self.grid.take(start, self.walker.time), events):
            if isinstance(item, Event):
                self._publish_event(item)
            else:
                self._joints_msg = messages.joint_state(item, self._joints_msg)
                self.pub_joints.publish(self._joints_msg)
                self._state_msg = messages.walker_state(item, self._state_msg)
                self.pub_state.publish(self._state_msg)
                if publish_clock:
                    messages.stamp(item.t, self._clock_msg.clock)
                    self.pub_clock.publish(self._clock_msg)
                self._publish_frames(item)
        if self.walker.fallen and self._fall_wall_time is None:
            self._fall_wall_time = time.monotonic()
        return events

    def _publish_frames(self, sample: SamplePoint) -> None:
        """/tf and walker/markers at a sample, when due: at their rates, and at the first sample of
        each step (after a heel strike or a reset the stance foot is another: a listener that
        interpolates between two /tf across it is wrong for at most one sample period)."""
        if self._tf_times.due(sample.t, force=sample.step != self._tf_step):
            self._tf_msg = messages.transforms(sample, self.geometry, self._tf_msg)
            self.pub_tf.publish(self._tf_msg)
            self._tf_step = sample.step
        stepped = self._trail.update(sample.step, sample.stance, sample.foot_position, sample.foot_height)
        if self._marker_times.due(sample.t, force=stepped):
            self.pub_markers.publish(frame_msgs.markers(self.geometry, self._trail.footprints,
                                                        messages.stamp(sample.t)))

    def _publish_event(self, event: Event) -> None:
        self.pub_events.publish(messages.gait_event(event))
        for switch_id, closed in messages.switch_transitions(event):
            self._publish_switch(switch_id, closed, event.time)
        log = self.get_logger().warning if event.type in (EventType.FALL, EventType.SCUFF) else self.get_logger().debug
        log(messages.describe_event(event))

    def _publish_switch(self, switch_id: int, closed: bool, t: float) -> None:
        self.switch_sequence += 1
        self.pub_switches.publish(messages.switch_event(switch_id, closed, t, self.switch_sequence,
                                                        self.get_clock().now().to_msg()))

    def _maybe_auto_reset(self) -> None:
        if self._fall_wall_time is None or not self._value("auto_reset"):
            return
        if time.monotonic() - self._fall_wall_time >= self._value("auto_reset_delay"):
            self.get_logger().info("auto reset after the fall")
            self._reset_to(self._initial_state(self._value("initial_state")), self.walker.stance)

    def _reset_to(self, state: WalkerState, stance: LegPair) -> None:
        self.walker.reset(state, stance=stance, time=self.walker.time)
        # A reset numbers the steps from 0 again: a running step request ends here.
        self._end_step_request(False, f"interrupted by a reset at step {self.walker.step}")
        self._fall_wall_time = None
        self._restart_sampling()
        self._set_down()

    def _describe_state(self) -> str:
        q, dq = self.walker.q, self.walker.dq
        return f"q = ({q[0]:.4f}, {q[1]:.4f}, {q[2]:.4f}) rad, dq = ({dq[0]:.4f}, {dq[1]:.4f}, {dq[2]:.4f}) rad/s"

    # -- services -----------------------------------------------------------------------------------
    def _srv_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._reset_to(self._initial_state(self._value("initial_state")), self.walker.stance)
        response.success, response.message = True, f"reset to {self._describe_state()}"
        return response

    def _srv_set_state(self, request: SetWalkerState.Request, response: SetWalkerState.Response):
        if request.to_fixed_point:
            try:
                self._reset_to(self.fixed_point, self.walker.stance)
            except ValueError as exc:  # no gait found for this walker
                response.success, response.message = False, f"no fixed point to reset to: {exc}"
                return response
            response.success, response.message = True, f"reset to the fixed point: {self._describe_state()}"
            return response
        phases = {WalkerStateMsg.PHASE_UNLOCKED: Phase.UNLOCKED, WalkerStateMsg.PHASE_LOCKED: Phase.LOCKED}
        if request.phase not in phases:
            response.success, response.message = False, f"phase {request.phase}: expected PHASE_UNLOCKED (0) or PHASE_LOCKED (1)"
            return response
        if request.stance_pair not in (LegPair.INNER, LegPair.OUTER):
            response.success, response.message = False, f"stance_pair {request.stance_pair}: expected 0 (inner) or 1 (outer)"
            return response
        state = WalkerState(tuple(map(float, request.q)), tuple(map(float, request.dq)), phases[request.phase])
        try:
            self._reset_to(state, LegPair(request.stance_pair))
        except ValueError as error:
            response.success, response.message = False, str(error)
            return response
        response.success, response.message = True, f"state set: {self._describe_state()}"
        return response

    def _srv_pause(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.clock.paused = True
        response.success, response.message = True, f"paused at t = {self.walker.time:.6f} s"
        return response

    def _srv_resume(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.clock.paused = False
        self.clock.rebase(self.walker.time)
        response.success, response.message = True, f"resumed at t = {self.walker.time:.6f} s"
        return response

    async def _srv_step(self, request: StepWalker.Request, response: StepWalker.Response) -> StepWalker.Response:
        """Walk ``request.steps`` heel strikes and answer at the last one (docs/sim_node.md).

        The steps are walked by the walker's thread, a chunk of simulation time per tick, published
        as they go; this coroutine waits for them without holding the executor, so the node's other
        services and parameters answer meanwhile. Refused (success false, at once): 0 steps, more
        than ``max_step_request``, a fallen walker, another step request still running. A fall or
        a reset (/walker/reset, /walker/set_state) ends the request early with success false. Pause
        and resume do not stop it; they say whether real-time walking follows the answer.
        """
        started = self._loop.call(partial(self._start_step_request, request.steps))
        result = await started if isinstance(started, Future) else started
        response.success, response.message, response.step_index, t = result
        response.sim_time = messages.stamp(t)
        return response

    def _start_step_request(self, steps: int) -> Union[Future, tuple]:
        """Start a request of ``steps`` heel strikes: its future answer, or at once the refusal."""
        bound = self._value("max_step_request")
        if steps == 0:
            reason = "steps: 0 steps asked; expected at least 1"
        elif steps > bound:
            reason = f"steps: {steps} steps asked; at most max_step_request = {bound} per request"
        elif self.walker.fallen:
            reason = "the walker has fallen: reset it first"
        elif self._stepping is not None:
            reason = f"a step request is still running (to step {self._stepping.goal}); wait for its answer"
        else:
            self._stepping = _StepRequest(self.walker.step + steps, Future())
            return self._stepping.done
        return False, reason, self.walker.step, self.walker.time

    def _step_on(self) -> None:
        """Walk a chunk of the running step request; answer it at its last heel strike or a fall."""
        goal = self._stepping.goal
        # With clutch knees, short chunks: the board's clutch states come in between them.
        chunk = MAX_CATCH_UP_CLUTCH if self.config.knee_mode == "clutch" else FAST_CHUNK
        self._advance(self.walker.time + chunk, heel_strikes=goal - self.walker.step)
        if self.walker.fallen:
            self._end_step_request(False, f"fell at step {self.walker.step}")
        elif self.walker.step >= goal:
            self._end_step_request(True, f"walked to step {self.walker.step}")

    def _end_step_request(self, success: bool, message: str) -> None:
        """Answer the running step request, if any, with the walker's step and time now."""
        if self._stepping is None:
            return
        # Real-time walking (when not paused) goes on from here, not from where the request began.
        self.clock.rebase(self.walker.time)
        self._answers.put((self._stepping.done, (success, message, self.walker.step, self.walker.time)))
        self._stepping = None

    # -- clutch mode -----------------------------------------------------------------------------------
    def _on_clutch_state(self, msg: ClutchState) -> None:
        stamped = msg.header.stamp.sec != 0 or msg.header.stamp.nanosec != 0
        late = (self.get_clock().now() - Time.from_msg(msg.header.stamp)).nanoseconds * 1e-9 if stamped else 0.0
        if self._clutch_known and not self.clock.paused and late > CLUTCH_STATE_LATE:
            # The walker takes the state now, not when the board applied it: say so, or a fall
            # it causes would look like the controller's.
            self.get_logger().warning(
                f"clutches {list(msg.engaged)} reached the simulator {1e3 * late:.0f} ms after the board applied "
                f"them (command {msg.command_sequence}): the walker took them that late")
        for pair in (LegPair.INNER, LegPair.OUTER):
            self.walker.set_clutch(pair, bool(msg.engaged[int(pair)]))
        if self._held_until is not None:  # the board answered the set-down: let go
            self._let_go(f"clutches {list(msg.engaged)} after the set-down")
        elif not self._clutch_known:
            self._clutch_known = True
            if self.config.knee_mode == "clutch" and self.clock.paused:
                # Set the robot down on its stance foot, and hold it until the board answers (an
                # armed controller releases the swing pair) or SET_DOWN_HOLD has passed (disarmed).
                self._set_down()
                self._held_until = time.monotonic() + SET_DOWN_HOLD
                self.get_logger().info(f"clutches {list(msg.engaged)}: set down, held until the board answers")

    def _let_go(self, why: str) -> None:
        """Stop holding the set-down robot: it walks from here."""
        self._held_until = None
        self.get_logger().info(f"{why}: walking")
        self.clock.paused = False
        self.clock.rebase(self.walker.time)

    def _set_down(self) -> None:
        """The robot is set down on its stance foot: that foot's switch closes (in clutch mode).

        This is the landing an armed controller learns from which pair stands, before the first
        step's heel strike: without it the first swing would be made with both knees locked.
        """
        if self.config.knee_mode == "clutch":
            self._publish_switch(*messages.set_down_transition(self.walker.stance), self.walker.time)


def main(args: Optional[list[str]] = None) -> int:
    """Run the node until SIGINT (exit code 0)."""
    return spin_node(SimNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
