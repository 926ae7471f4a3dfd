"""Property test of the whole board link: a random walk of the robot, sent as the board sends it,
damaged on the wire, through the real decoders, acceptance rules and state machine.

The board-side model is the ground truth: switch edges in gait order (the swing pair's knee
straightens, its foot lands, the other pair lifts off), contact bounces, the stance foot landing
again, random gaps (the same microsecond included), a heartbeat every 10 ms of board time with
``next_seq`` and the uptime, board resets (boot + 1, numbering from 0, the clock restarting or
not), episodes of the board's safe state, and a board clock that may start just before its 32-bit
microsecond wrap. The frames (serial bytes of ``serial_frames.encode``, CAN ``(id, data)`` of
``can_frames.encode``) then suffer any mix of: drop, duplicate, replay of an older frame, swap of
neighbours, truncation, a bit flip (serial: in the bytes; CAN: the controller's CRC turns it into
an error frame), a seq, boot or time field changed and re-encoded (a valid frame), a far-future
sequence number, arrival jitter and host stalls (arrivals bunched at the stall's end). A changed
sequence number lands outside the acceptance window (ahead or behind), where the rules must see
it; a believable one (a few numbers ahead) is ``test_a_believable_sequence_lie_swallows_no_landing``.

The host side is :class:`kw_controller_node.boards.link.BoardLink` (the adapter's dispatch) and
:func:`~kw_controller_node.boards.link.react` (the controller node's), with host times from the
model. Checked after every frame:

* **safety**: while the machine is armed, its command engages the pair whose foot landed last,
  as of the newest frame the host has believed (the host cannot know of a landing before it has
  believed a frame the board sent after it);
* no switch event is believed twice (a copy of a believed frame is rejected), unless the host
  renumbered in between (a board restart, or a heartbeat contradicting the numbering: both doubts);

and at the end of a walk (after a clean tail of heartbeats): every good frame was decoded; every
damaged frame is counted by the decoder; every event of the last boot the host synchronised on
was believed or counted lost; every fault the link raised was counted by the state machine.

:func:`check_walks` runs the property for any number of examples and counts the violations
(``benchmarks/bench_protocol_fuzz.py`` runs it for 1e4 and more).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional, Union

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from kw_contract.joints import LegPair
from kw_controller_node.boards.events import BoardFault, SwitchReceived
from kw_controller_node.boards.link import BoardLink, HeartbeatBelieved, react
from kw_controller_node.fsm import ClutchFsm, FaultKind
from kw_controller_node.protocol.acceptance import BoardSync
from kw_controller_node.protocol import can_frames, serial_frames
from kw_controller_node.protocol.messages import U8, U16, U32, BoardHeartbeat, Message, SwitchEvent
from kw_controller_node.signals import SAFE_CLUTCHES, Switch

DEBOUNCE_US = 5000
HEARTBEAT_US = 10_000
HOST0_NS = 10**15  # the host's clock when the board's true time is 0: an unrelated origin
WIRE_DELAY_NS = 200_000
TAIL_HEARTBEATS = 3  # clean heartbeats at the end, so the host hears the board's last word
WINDOW = BoardSync().window
LINK_FAULTS = (FaultKind.EVENTS_LOST, FaultKind.BOARD_RESTART, FaultKind.SEQUENCE_MISMATCH,
               FaultKind.DUPLICATE_STORM, FaultKind.BOARD_SAFE_STATE)

BoardMessage = Union[BoardHeartbeat, SwitchEvent]


# -- the board: the ground truth ------------------------------------------------------------------
@dataclass(frozen=True)
class Sent:
    """One frame the board sent: ``index`` in sending order, at true time ``t_us``; ``stance`` is the
    pair whose foot had landed last when it was sent (None before the first landing)."""

    index: int
    t_us: int
    msg: BoardMessage
    stance: Optional[LegPair]


MOVES = ("step", "step", "step", "step", "step", "step", "reland", "reset", "reset_clock", "safe")


@st.composite
def board_runs(draw: st.DrawFn) -> list[Sent]:
    """What the board sends during a random walk (see the module docstring), in sending order."""
    stance = draw(st.sampled_from(list(LegPair)))  # the truth; the host does not know it
    u0 = draw(st.sampled_from([0, 5_000_000, U32 + 1 - 300_000]))  # uptime at t = 0 (near the us wrap too)
    moves = draw(st.lists(st.tuples(st.sampled_from(MOVES), st.integers(0, 150_000),
                                    st.lists(st.integers(1, DEBOUNCE_US + 2000), max_size=3)),
                          min_size=1, max_size=30))
    sent: list[Sent] = []
    boot, seq, origin_us = draw(st.integers(0, U8)), 0, -u0  # uptime_us = t - origin_us
    safe_until = -1
    knee_straight = draw(st.booleans())  # of the swing pair
    t = next_hb = 0

    def heartbeats_until(t_us: int) -> None:
        nonlocal next_hb
        while next_hb <= t_us:
            safe = next_hb < safe_until
            clutches = SAFE_CLUTCHES if safe else SAFE_CLUTCHES.with_pair(stance.other(), knee_straight)
            uptime_ms = ((next_hb - origin_us) // 1000) & U32
            sent.append(Sent(len(sent), next_hb, BoardHeartbeat(boot, uptime_ms, seq, clutches, safe), stance))
            next_hb += HEARTBEAT_US

    def edge(switch: Switch, closed: bool, t_us: int) -> None:
        nonlocal seq, stance
        heartbeats_until(t_us)
        if closed and not switch.is_knee:
            stance = switch.pair  # a landing: this pair carries the robot now
        ev = SwitchEvent(switch, closed, (t_us - origin_us) & U32, seq, boot)
        sent.append(Sent(len(sent), t_us, ev, stance))
        seq = (seq + 1) & U16

    def closing(switch: Switch, t_us: int, bounces: list[int]) -> int:
        edge(switch, True, t_us)
        for off in sorted(bounces):  # contact bounce: open and close again, same microsecond
            edge(switch, False, t_us + off)
            edge(switch, True, t_us + off)
        return t_us + max(bounces, default=0)

    for move, gap, bounces in moves:
        t += gap
        swing = stance.other()
        if move == "step" and not knee_straight:
            t = closing(Switch.knee(swing), t, bounces)
            knee_straight = True
        elif move == "step":
            t = closing(Switch.foot(swing), t, bounces)  # swing lands: it stands now
            edge(Switch.foot(swing.other()), False, t + 2000)  # the other pair lifts off
            edge(Switch.knee(swing.other()), False, t + 4000)  # and its knee bends
            t += 4000
            knee_straight = False
        elif move == "reland":  # the stance foot slips and lands again
            edge(Switch.foot(stance), False, t)
            t = closing(Switch.foot(stance), t + gap // 8, bounces)
        elif move == "safe":  # the board stops hearing the host and holds both clutches for a while
            heartbeats_until(t)
            safe_until = t + gap
        else:  # board reset: a new boot numbers from 0; its clock restarts, or not
            heartbeats_until(t)
            boot, seq = (boot + 1) & U8, 0
            if move == "reset_clock":
                origin_us = t
    heartbeats_until(t + HEARTBEAT_US * TAIL_HEARTBEATS)
    return sent


# -- the wire -----------------------------------------------------------------------------------------
@dataclass
class Unit:
    """One frame on the wire: what the board sent, the message encoded (a changed field included),
    damage (``flip`` at bit ``arg``, ``truncate`` to ``arg`` bytes), a copy of an earlier frame, the arrival."""

    sent: Sent
    msg: BoardMessage
    damage: str = ""
    arg: int = 0
    copy: bool = False
    arrival_ns: int = 0
    jitter_ns: int = 0

    @property
    def intact(self) -> bool:
        """True if the frame is what the board sent (a copy of one included)."""
        return not self.damage and self.msg == self.sent.msg


FAULTS = ("drop", "duplicate", "replay", "reorder", "truncate", "flip", "field", "future", "jitter", "stall")
faults = st.lists(st.tuples(st.sampled_from(FAULTS), st.integers(0, 10**6), st.integers(0, 2**31)), max_size=12)


def change_field(msg: BoardMessage, arg: int, believable_seq: bool) -> BoardMessage:
    """``msg`` with its seq, boot or time field (``arg % 3``) changed, still in range: by a small
    step (up to 70 either way: inside the acceptance windows, where a wrong value is believable)
    when ``arg // 3`` is even, else by any amount. A sequence number is moved by a small step only
    with ``believable_seq``; otherwise it lands outside the window ahead or behind (see the module
    docstring of the test: a believable wrong number is a lie the host cannot always see through)."""
    if isinstance(msg, SwitchEvent):
        name, top = [("seq", U16), ("boot", U8), ("t_us", U32)][arg % 3]
    else:
        name, top = [("next_seq", U16), ("boot", U8), ("uptime_ms", U32)][arg % 3]
    value = arg // 6
    if "seq" in name and not believable_seq:
        delta = WINDOW + 1 + value % (U16 - WINDOW)
    else:
        delta = ((value % 141 - 70) or 1) if arg // 3 % 2 == 0 else value % top or 1
    return dataclasses.replace(msg, **{name: (getattr(msg, name) + delta) & top})


def wire(run: list[Sent], faults: list[tuple[str, int, int]], frame_len: int,
         believable_seq: bool = False) -> list[Unit]:
    """The frames as they reach the host: ``faults`` applied to the run's frames, arrivals set.

    The last ``TAIL_HEARTBEATS`` frames are left clean, so the host always hears the board's last word.
    """
    body = [Unit(s, s.msg) for s in run[:-TAIL_HEARTBEATS]]
    stalls: list[tuple[int, int]] = []
    for kind, pos, arg in faults:
        if not body:
            break
        i = pos % len(body)
        u = body[i]
        if kind == "drop":
            del body[i]
        elif kind == "duplicate":
            body.insert(i + 1, dataclasses.replace(u, copy=True))
        elif kind == "replay":  # an older frame, once more, after the newer ones
            old = body[max(0, i - 1 - arg % 50)]
            body.insert(i + 1, dataclasses.replace(old, copy=True))
        elif kind == "reorder" and i + 1 < len(body):
            body[i], body[i + 1] = body[i + 1], u
        elif kind == "truncate":
            u.damage, u.arg = "truncate", 1 + arg % (frame_len - 1)
        elif kind == "flip":
            u.damage, u.arg = "flip", arg
        elif kind == "field":
            u.msg = change_field(u.msg, arg, believable_seq)
        elif kind == "future":
            seq_name = "seq" if isinstance(u.msg, SwitchEvent) else "next_seq"
            u.msg = dataclasses.replace(u.msg, **{seq_name: (getattr(u.msg, seq_name) + 65 + arg % 32_700) & U16})
        elif kind == "jitter":
            u.jitter_ns = (arg % 30_000) * 1000
        elif kind == "stall":  # the host does not read for up to 3 s from this frame's arrival on
            stalls.append((i, (arg % 3_000_000) * 1000))
    units = body + [Unit(s, s.msg) for s in run[-TAIL_HEARTBEATS:]]
    arrival = 0
    for j, u in enumerate(units):  # one FIFO: a late frame delays the ones behind it
        nominal = units[j - 1].arrival_ns if u.copy and j else HOST0_NS + u.sent.t_us * 1000 + WIRE_DELAY_NS
        arrival = u.arrival_ns = max(arrival, nominal + u.jitter_ns)
    for i, length in stalls:
        if i < len(units):
            end = units[i].arrival_ns + length
            for u in units[i:]:
                if u.arrival_ns <= end:
                    u.arrival_ns = end
    for j in range(1, len(units)):  # a stall's end stays before the frames after it
        units[j].arrival_ns = max(units[j].arrival_ns, units[j - 1].arrival_ns)
    return units


def serial_bytes(u: Unit) -> bytes:
    """The bytes of ``u`` on the serial line."""
    frame = bytearray(serial_frames.encode(u.msg))
    if u.damage == "flip":
        frame[u.arg // 8 % len(frame)] ^= 1 << (u.arg % 8)
    elif u.damage == "truncate":
        del frame[u.arg:]
    return bytes(frame)


class SerialWire:
    """The serial line into the real :class:`serial_frames.SerialDecoder`."""

    name = "serial"
    frame_len = len(serial_frames.encode(BoardHeartbeat(0, 0, 0, SAFE_CLUTCHES)))

    def __init__(self) -> None:
        self.decoder = serial_frames.SerialDecoder()

    def feed(self, u: Unit) -> list[Message]:
        """The messages decoded once ``u`` has arrived."""
        return self.decoder.feed(serial_bytes(u))

    def counted(self) -> int:
        """Damage the decoder counted: rejected candidates and skipped bytes (a flipped start byte)."""
        return self.decoder.stats.bad_frames + self.decoder.stats.skipped_bytes


class CanWire:
    """The CAN bus into the real :class:`can_frames.CanDecoder`; a flipped bit fails the controller's
    CRC and arrives as an error frame, a truncated frame as a short one."""

    name = "can"
    frame_len = 8

    def __init__(self) -> None:
        self.decoder = can_frames.CanDecoder()

    def feed(self, u: Unit) -> list[Message]:
        """The message decoded from ``u`` (none for a bad frame)."""
        arb, data = can_frames.encode(u.msg)
        if u.damage == "truncate":
            data = data[:u.arg]
        msg = self.decoder.decode(arb, data, is_error_frame=u.damage == "flip")
        return [] if msg is None else [msg]

    def counted(self) -> int:
        """Damage the decoder counted: error frames and frames of the wrong length."""
        return self.decoder.stats.error_frames + self.decoder.stats.bad_length


WIRES = {"serial": SerialWire, "can": CanWire}


# -- the host, and the checks ---------------------------------------------------------------------------
@dataclass
class WalkResult:
    """What one walk did: the first violation (None if none) and figures for the benchmark."""

    violation: Optional[str] = None
    inputs: int = 0
    walking_checks: int = 0  # checks made with the machine in a walking state (the interesting ones)
    faults: dict[FaultKind, int] = field(default_factory=dict)


def is_subsequence(small: list, big: list) -> bool:
    """True if ``small`` appears in ``big`` in order (not necessarily contiguous)."""
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


def run_walk(run: list[Sent], faults: list[tuple[str, int, int]], wire_name: str,
             believable_seq: bool = False) -> WalkResult:
    """Send ``run`` over ``wire_name`` with ``faults`` (``believable_seq``: see :func:`change_field`),
    through the real host side; check after every frame."""
    link_wire = WIRES[wire_name]()
    units = wire(run, faults, link_wire.frame_len, believable_seq)
    origin: dict[Message, int] = {}  # a message as encoded -> the board frame it came from
    for u in units:
        origin.setdefault(u.msg, u.sent.index)
    link = BoardLink()
    fsm = ClutchFsm(debounce_us=DEBOUNCE_US)
    fsm.arm()
    result = WalkResult()
    horizon = -1  # the newest board frame the host believed
    # (boot, seq) of believed events -> the numbering epoch then (restarts and renumberings, each a doubt)
    believed: dict[tuple[int, int], int] = {}
    link_faults = {k: 0 for k in FaultKind}
    # Where the host's numbering of the board's events last started (a sync, or a heartbeat that reset it):
    # boot, next_seq, the board frame, noticed() then.
    numbering: Optional[tuple[int, int, int, int]] = None
    decoded: list[Message] = []
    for u in units:
        result.inputs += 1
        msgs = link_wire.feed(u)
        decoded += msgs
        for msg in msgs:
            epoch = link.sync.counters.restarts + link_faults[FaultKind.SEQUENCE_MISMATCH]
            was_synced = link.sync.boot
            events = link.receive(msg, u.arrival_ns)
            for event in events:
                react(fsm, event, u.arrival_ns)
                if isinstance(event, BoardFault):
                    link_faults[event.kind] += 1
                elif isinstance(event, SwitchReceived):
                    key = (event.event.boot, event.event.seq)
                    if u.copy and msg == u.msg and believed.get(key) == epoch:
                        return dataclasses.replace(result, violation=(
                            f"{wire_name}: a copy of believed event {key} was believed again (frame {u.sent.index})"))
                    believed[key] = epoch
                    horizon = max(horizon, origin.get(msg, u.sent.index))
                elif isinstance(event, HeartbeatBelieved):
                    horizon = max(horizon, origin.get(msg, u.sent.index))
            # A heartbeat that contradicts the numbering, or a restart (a new boot, or the board's word
            # against the host's record of its boot): the numbering starts again from it.
            renumbered = any(isinstance(e, BoardFault)
                             and e.kind in (FaultKind.SEQUENCE_MISMATCH, FaultKind.BOARD_RESTART) for e in events)
            if isinstance(msg, BoardHeartbeat) and (link.sync.boot != was_synced or renumbered):
                numbering = (msg.boot, msg.next_seq, origin.get(msg, -1), noticed(link, link_faults))
        stance = run[horizon].stance if horizon >= 0 else None
        if fsm.armed and stance is not None:
            result.walking_checks += fsm.state.walking
            if not fsm.command.engaged(stance):
                return dataclasses.replace(result, violation=(
                    f"{wire_name}: after frame {u.sent.index} ({u.msg}, damage {u.damage or 'none'}, arrival "
                    f"{u.arrival_ns - HOST0_NS} ns) the machine is {fsm.state.name} commanding {fsm.command}, "
                    f"but {stance.name} stands (board frame {horizon}: {run[horizon].msg})"))
    result.faults = {k: n for k, n in fsm.counters.faults_by_kind.items() if n}
    return dataclasses.replace(result, violation=end_of_walk_problem(
        wire_name, run, units, decoded, link_wire, link, fsm, link_faults, numbering, believed))


def noticed(link: BoardLink, link_faults: dict[FaultKind, int]) -> int:
    """What the host counted that can stand for a switch event it did not believe: events lost, frames
    rejected, and heartbeats whose numbering contradicted the events accepted (they reset it)."""
    c = link.sync.counters
    return c.events_lost + c.rejected_total + link_faults[FaultKind.SEQUENCE_MISMATCH]


def end_of_walk_problem(wire_name: str, run: list[Sent], units: list[Unit], decoded: list[Message],
                        link_wire: Union[SerialWire, CanWire], link: BoardLink, fsm: ClutchFsm,
                        link_faults: dict[FaultKind, int], numbering: Optional[tuple[int, int, int, int]],
                        believed: dict[tuple[int, int], int]) -> Optional[str]:
    """The accounting checks of a finished walk (see the module docstring); None if all hold."""
    good = [u.msg for u in units if not u.damage]
    if not is_subsequence(good, decoded):
        return f"{wire_name}: a good frame was not decoded"
    damaged = sum(1 for u in units if u.damage)
    if link_wire.counted() < damaged:
        return f"{wire_name}: {damaged} damaged frames, the decoder counted {link_wire.counted()}"
    for kind in LINK_FAULTS:
        if fsm.counters.faults_by_kind[kind] != link_faults[kind]:
            return (f"{wire_name}: the link raised {link_faults[kind]} {kind.name}, "
                    f"the machine counted {fsm.counters.faults_by_kind[kind]}")
    if link.sync.counters.restarts != link_faults[FaultKind.BOARD_RESTART]:
        return f"{wire_name}: {link.sync.counters.restarts} restarts but {link_faults[FaultKind.BOARD_RESTART]} faults"
    last = run[-1].msg
    if link.sync.boot != last.boot or numbering is None:
        return f"{wire_name}: the host is not in the board's last boot {last.boot} after a clean tail"
    boot, first_seq, index, noticed_before = numbering
    sent_seqs = {s.msg.seq for s in run if isinstance(s.msg, SwitchEvent) and s.msg.boot == boot
                 and s.index > index and (s.msg.seq - first_seq) & U16 < (last.next_seq - first_seq) & U16}
    missing = {q for q in sent_seqs if (boot, q) not in believed}
    counted = noticed(link, link_faults) - noticed_before
    if counted < len(missing):
        return (f"{wire_name}: {len(missing)} events of boot {boot} never believed ({sorted(missing)[:8]}...), "
                f"{counted} counted lost, rejected or contradicted")
    return None


walk_args = dict(run=board_runs(), faults=faults, wire_name=st.sampled_from(sorted(WIRES)))


def check_walks(max_examples: int, *, believable_seq: bool = False, stop_at_first: bool = True) -> list[str]:
    """Run the property for ``max_examples`` random walks; the violations found (at most one with
    ``stop_at_first``, shrunk to a minimal walk; else every one, unshrunk)."""
    found: list[str] = []

    def walk(run: list[Sent], faults: list, wire_name: str) -> None:
        problem = run_walk(run, faults, wire_name, believable_seq).violation
        if problem is not None:
            found.append(problem)
            if stop_at_first:
                raise AssertionError(problem)

    config = settings(max_examples=max_examples, deadline=None, database=None,
                      phases=list(Phase) if stop_at_first else [Phase.generate],
                      suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    try:
        config(given(**walk_args)(walk))()
    except AssertionError:
        return found[-1:]  # the shrunk one
    return found


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(**walk_args)
def test_no_wire_input_releases_the_stance_clutch(run: list[Sent], faults: list, wire_name: str) -> None:
    problem = run_walk(run, faults, wire_name).violation
    assert problem is None, problem


def test_a_believable_sequence_lie_swallows_no_landing() -> None:
    """The inner landing (seq 1) arrives as seq 5 with a valid CRC: believed (events 1..4 lost, doubt,
    then the machine syncs on it, rightly: inner stands). The board's real events 2..4 then come
    after their numbers were passed (OUT_OF_ORDER: a doubt, both clutches engaged), its real seq 5,
    the outer landing, is a duplicate of the lie, and the heartbeat saying next 4 contradicts the
    numbers believed: the machine never releases the outer clutch while the outer pair stands.
    (Found by this property test in an earlier version of the rules, which took the real events for
    duplicates and the heartbeat for CAN reordering.)"""
    inner, outer = LegPair.INNER, LegPair.OUTER
    edges = [(1000, Switch.INNER_KNEE, True, outer), (2000, Switch.INNER_FOOT, True, inner),
             (4000, Switch.OUTER_FOOT, False, inner), (6000, Switch.OUTER_KNEE, False, inner),
             (12_000, Switch.OUTER_KNEE, True, inner), (14_000, Switch.OUTER_FOOT, True, outer)]
    run: list[Sent] = []
    seq = 0
    for t in range(0, 60_000, 1000):
        if t % HEARTBEAT_US == 0:
            run.append(Sent(len(run), t, BoardHeartbeat(0, t // 1000, seq, SAFE_CLUTCHES),
                            run[-1].stance if run else outer))
        for t_us, switch, closed, stance in edges:
            if t_us == t:
                run.append(Sent(len(run), t, SwitchEvent(switch, closed, t, seq, 0), stance))
                seq += 1
    lie = 6 * (4 + 70)  # change_field: the seq field, 4 ahead
    assert change_field(run[2].msg, lie, True).seq == 5
    for wire_name in WIRES:
        assert run_walk(run, [("field", 2, lie)], wire_name, believable_seq=True).violation is None
