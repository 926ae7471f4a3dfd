"""The four-state knee-clutch controller of thesis section 4.1.3 (Fig. 4-5), as a pure state machine.

The machine waits, in this order, for the inside (inner pair) kneestrike, the inside heelstrike,
the outside (outer pair) kneestrike and the outside heelstrike, and then again. At each
kneestrike it engages the clutch of the pair that struck (locks its knee); at each heelstrike it
releases the clutch of the other pair, which becomes the new swing pair.

Input: ``(switch, closed, board timestamp in microseconds)`` and the faults the board link
reports. Output: a :class:`Reaction`, with the new clutch command when it changed. No clocks,
threads or I/O: the caller owns them.

Rules (also in ``docs/board-protocol.md``):

* **Never blind.** The machine starts disarmed (both clutches engaged). :meth:`arm` does not pick
  a walking state: it enters ``SYNCING`` (both engaged) and the machine starts walking at the
  next heelstrike it sees, because a foot that lands is the one unambiguous fact about which pair
  stands: the pair that landed last carries the robot. Its clutch stays engaged; the other pair
  is released and swings. Only a fresh landing counts (``sync_max_age_us``): a late one may have
  been followed by a landing of the other pair that is still on its way.
* **Fail safe on doubt.** A fault that leaves the machine unsure of who stands (a lost event, a
  board restart, a sequence that contradicts itself, a duplicate storm, the board in its safe
  state, a clutch that is not what was commanded, a stalled host, a clock that runs backwards, a
  closing that reaches the walking machine more than ``sync_max_age_us`` after it happened:
  :meth:`doubt`) takes a walking machine to ``SYNCING``: both engaged until the next heelstrike.
  A lost link takes it to ``LINK_LOST`` (both engaged) and, when the link is back
  (:meth:`link_up`), to ``SYNCING``.
* Only *closing* edges drive the machine: a knee switch closes when the knee straightens, a foot
  switch when the foot lands. Openings only update the reported switch state, so a board that
  reports held contacts and one that reports short pulses drive the machine alike.
* Debounce: a closing edge of a switch less than ``debounce_us`` after the last *accepted* closing
  edge of the same switch is a bounce: counted, otherwise ignored. The leading edge is acted on
  at once, because a late knee lock is what the thesis's robot suffered from. One closing is never
  debounced: the foot of the pair whose clutch is released (a foot on the ground with a free knee
  must be locked whatever the timing says).
* Faults seen by the machine itself, in a walking state that waits for the swing pair X, with Y in
  stance:

  - X's foot closes while waiting for X's knee: ``BENT_KNEE_LANDING``, the landing the model calls
    a fall (thesis section 3.1). Both clutches are engaged and the machine latches ``FALLEN``.
  - a knee switch closes that is not awaited (Y's knee, or X's knee again while waiting for X's
    heel): ``UNEXPECTED_KNEE``. The knee is engaged already; nothing changes.
  - Y's foot closes (the stance foot bounced or slipped and landed again): ``UNEXPECTED_FOOT``.
    Nothing changes: Y stays engaged.

* Disarmed or fallen, the command is :data:`SAFE_CLUTCHES` (both engaged) and switch events are
  counted as ignored. :meth:`disarm` stops, :meth:`reset` clears a latched fall and the counters.

Invariant: a pair's clutch is released only at an accepted heelstrike of the other pair, whose
clutch is engaged at that moment; so the clutch of the pair that carries the robot is never
released. ``test/test_fsm_property.py`` checks this against an independent model of who stands.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Optional

from kw_contract.codes import ControllerStateCode as Code
from kw_contract.joints import LegPair

from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch


class FsmState(IntEnum):
    """States of the machine; 0..3 are the walking cycle of thesis Fig. 4-5, in order. The values
    are those ``ControllerState.fsm_state`` publishes."""

    WAIT_INNER_KNEE = Code.WAIT_INNER_KNEESTRIKE
    WAIT_INNER_HEEL = Code.WAIT_INNER_HEELSTRIKE
    WAIT_OUTER_KNEE = Code.WAIT_OUTER_KNEESTRIKE
    WAIT_OUTER_HEEL = Code.WAIT_OUTER_HEELSTRIKE
    FALLEN = Code.FALLEN
    LINK_LOST = Code.LINK_LOST
    SYNCING = Code.SYNCING  # armed, both engaged, waiting for a heelstrike to know which pair stands
    DISARMED = Code.DISARMED

    @property
    def walking(self) -> bool:
        """True for the four states of the walking cycle."""
        return self.value <= 3

    @property
    def armed(self) -> bool:
        """True for the states an :meth:`ClutchFsm.arm` leads to (walking, syncing, link lost)."""
        return self.walking or self in (FsmState.SYNCING, FsmState.LINK_LOST)

    @property
    def swing_pair(self) -> LegPair:
        """The pair the walking state waits for (the swing pair). Raises ValueError otherwise."""
        if not self.walking:
            raise ValueError(f"state {self.name} has no swing pair (not a walking state)")
        return LegPair.INNER if self.value <= 1 else LegPair.OUTER

    @property
    def awaited_switch(self) -> Switch:
        """The switch whose closing the walking state waits for. Raises ValueError otherwise."""
        pair = self.swing_pair
        return Switch.knee(pair) if self.value % 2 == 0 else Switch.foot(pair)

    @property
    def command(self) -> ClutchCommand:
        """The clutch command held in this state."""
        if not self.walking:
            return SAFE_CLUTCHES
        if self.value % 2 == 1:  # waiting for a heelstrike: the swing knee is locked too
            return SAFE_CLUTCHES
        return SAFE_CLUTCHES.with_pair(self.swing_pair, False)

    @staticmethod
    def swing_start(pair: LegPair) -> "FsmState":
        """The walking state right after a heelstrike that left ``pair`` swinging."""
        return FsmState.WAIT_INNER_KNEE if pair is LegPair.INNER else FsmState.WAIT_OUTER_KNEE


class FaultKind(IntEnum):
    """Kinds of faults; values are stable (``docs/board-protocol.md``)."""

    BENT_KNEE_LANDING = 0  # the swing foot landed before its knee locked: a fall, latched
    UNEXPECTED_KNEE = 1  # a knee closed that was not awaited: nothing changes
    UNEXPECTED_FOOT = 2  # the stance foot closed again: nothing changes
    CLOCK_BACKWARDS = 3  # an event older than the previous one reached the machine: doubt
    LINK_LOST = 4  # the board is not heard: both engaged until the link is back, then syncing
    EVENTS_LOST = 5  # switch events the board numbered never arrived: doubt
    BOARD_RESTART = 6  # the board's heartbeat states a new boot: doubt
    SEQUENCE_MISMATCH = 7  # the board's count of events contradicts the events accepted: doubt
    DUPLICATE_STORM = 8  # many repeated or replayed events in a short time: doubt
    BOARD_SAFE_STATE = 9  # the board says it holds its safe state (it stopped hearing the host): doubt
    CLUTCH_MISMATCH = 10  # the clutches the board applied differ from the command: doubt
    HOST_STALL = 11  # the host's own loop ran late (the board may have gone safe meanwhile): doubt
    LATE_EVENT = 12  # a closing reached the walking machine more than sync_max_age after it happened: doubt

    @property
    def doubt(self) -> bool:
        """True for the faults that leave the machine unsure of who stands (answered by :meth:`ClutchFsm.doubt`)."""
        return self in DOUBTS


DOUBTS = frozenset({FaultKind.CLOCK_BACKWARDS, FaultKind.EVENTS_LOST, FaultKind.BOARD_RESTART,
                    FaultKind.SEQUENCE_MISMATCH, FaultKind.DUPLICATE_STORM, FaultKind.BOARD_SAFE_STATE,
                    FaultKind.CLUTCH_MISMATCH, FaultKind.HOST_STALL, FaultKind.LATE_EVENT})


class Outcome(IntEnum):
    """What the machine did with one input."""

    ACCEPTED = 0  # the awaited closing edge: the machine advanced
    OPENED = 1  # an opening edge: state of the switch recorded, nothing else
    BOUNCE = 2  # a closing edge inside the debounce window
    IGNORED = 3  # disarmed, latched, or a knee while syncing: recorded and counted only
    FAULT = 4  # see ``Reaction.fault``
    COMMAND = 5  # arm / disarm / reset / link_lost / link_up
    SYNCED = 6  # a heelstrike while syncing: the machine knows who stands and walks


@dataclass(frozen=True)
class Reaction:
    """The result of one input: what happened, the state after it, and the new command if it changed."""

    outcome: Outcome
    state: FsmState
    command: Optional[ClutchCommand]
    fault: Optional[FaultKind] = None
    fell: bool = False


@dataclass
class FsmCounters:
    """Counters since construction or the last :meth:`ClutchFsm.reset`."""

    events: int = 0  # every switch input
    accepted: int = 0  # awaited edges (each advances the cycle by one state)
    heelstrikes: int = 0  # accepted heelstrikes = walking steps
    syncs: int = 0  # heelstrikes that ended a SYNCING
    stale_landings: int = 0  # heelstrikes too old to end a SYNCING (later news may be on its way)
    bounces: int = 0
    ignored: int = 0
    faults: int = 0
    faults_by_kind: dict[FaultKind, int] = field(default_factory=lambda: {k: 0 for k in FaultKind})


class FsmError(ValueError):
    """A request the machine refuses in its present state (the message says why)."""


class ClutchFsm:
    """The four-state clutch controller (see the module docstring for the rules).

    Args:
        debounce_us: the debounce window in microseconds of board time (>= 0).
        sync_max_age_us: the oldest a heelstrike may be (from the board's time of it to its
            handling) and still end a ``SYNCING``: an older one may have been followed by a landing
            of the other pair that is still on its way (a stalled wire or host delivers in bursts);
            also the oldest any closing may be for a walking machine to act on it (``LATE_EVENT``).
    """

    def __init__(self, debounce_us: int = 5000, sync_max_age_us: int = 100_000) -> None:
        if debounce_us < 0:
            raise FsmError(f"debounce_us must be >= 0, got {debounce_us}")
        if sync_max_age_us <= 0:
            raise FsmError(f"sync_max_age_us must be > 0, got {sync_max_age_us}")
        self.debounce_us = int(debounce_us)
        self.sync_max_age_us = int(sync_max_age_us)
        self.counters = FsmCounters()
        self.switch_closed: dict[Switch, Optional[bool]] = {s: None for s in Switch}
        self._last_close_us: dict[Switch, Optional[int]] = {s: None for s in Switch}
        self._last_t_us: Optional[int] = None
        self._state = FsmState.DISARMED

    @property
    def state(self) -> FsmState:
        """The present state."""
        return self._state

    @property
    def command(self) -> ClutchCommand:
        """The clutch command the machine holds now."""
        return self._state.command

    @property
    def armed(self) -> bool:
        """True from :meth:`arm` until :meth:`disarm`, :meth:`reset` or a fall."""
        return self._state.armed

    def _go(self, state: FsmState, outcome: Outcome, fault: Optional[FaultKind] = None,
            fell: bool = False) -> Reaction:
        before = self._state.command
        self._state = state
        after = state.command
        return Reaction(outcome, state, after if after != before else None, fault, fell)

    def _fault(self, kind: FaultKind, state: Optional[FsmState] = None) -> Reaction:
        self.counters.faults += 1
        self.counters.faults_by_kind[kind] += 1
        new = self._state if state is None else state
        return self._go(new, Outcome.FAULT, kind, fell=new is FsmState.FALLEN)

    def _forget_timing(self) -> None:
        self._last_close_us = {s: None for s in Switch}
        self._last_t_us = None

    def on_switch(self, switch: Switch, closed: bool, t_us: int, age_us: int = 0) -> Reaction:
        """Feed one switch edge: ``switch`` is now ``closed`` (True) or open, at board time ``t_us``;
        ``age_us``: how long ago that was, by the host's clock (0 when unknown: a simulated board)."""
        switch = Switch(switch)
        self.counters.events += 1
        if self._last_t_us is not None and t_us < self._last_t_us:
            self.switch_closed[switch] = bool(closed)
            reaction = self.doubt(FaultKind.CLOCK_BACKWARDS)
            self._last_t_us = t_us
            return reaction
        self._last_t_us = t_us
        self.switch_closed[switch] = bool(closed)
        if not closed:
            return self._go(self._state, Outcome.OPENED)
        last = self._last_close_us[switch]
        free_foot = (self._state.walking and not switch.is_knee
                     and not self._state.command.engaged(switch.pair))
        if last is not None and t_us - last < self.debounce_us and not free_foot:
            self.counters.bounces += 1
            return self._go(self._state, Outcome.BOUNCE)
        self._last_close_us[switch] = t_us
        if self._state is FsmState.SYNCING and not switch.is_knee:
            if age_us > self.sync_max_age_us:
                self.counters.stale_landings += 1
                return self._go(self._state, Outcome.IGNORED)
            self.counters.syncs += 1
            return self._go(FsmState.swing_start(switch.pair.other()), Outcome.SYNCED)
        if not self._state.walking:
            self.counters.ignored += 1
            return self._go(self._state, Outcome.IGNORED)
        if age_us > self.sync_max_age_us:
            # Acted on now, a late closing commands what was right when it happened: a heelstrike
            # from before a host stall would release the pair that has stood since.
            return self.doubt(FaultKind.LATE_EVENT)
        return self._walking_close(switch)

    def _walking_close(self, switch: Switch) -> Reaction:
        state = self._state
        if switch is state.awaited_switch:
            self.counters.accepted += 1
            if switch.is_knee:
                return self._go(FsmState(state.value + 1), Outcome.ACCEPTED)
            self.counters.heelstrikes += 1
            return self._go(FsmState.swing_start(switch.pair.other()), Outcome.ACCEPTED)
        swing = state.swing_pair
        if switch is Switch.foot(swing):  # waiting for the knee, and the foot landed first
            return self._fault(FaultKind.BENT_KNEE_LANDING, FsmState.FALLEN)
        if switch.is_knee:
            return self._fault(FaultKind.UNEXPECTED_KNEE)
        return self._fault(FaultKind.UNEXPECTED_FOOT)

    def arm(self) -> Reaction:
        """Arm: ``SYNCING`` (both engaged) until the next heelstrike shows which pair stands. Only from DISARMED."""
        if self._state is not FsmState.DISARMED:
            raise FsmError(f"arm: refused in state {self._state.name}; "
                           "only a disarmed machine can be armed (reset a fall first)")
        return self._go(FsmState.SYNCING, Outcome.COMMAND)

    def disarm(self) -> Reaction:
        """Stop walking: both clutches engaged. A fall stays latched (reset clears it)."""
        new = FsmState.FALLEN if self._state is FsmState.FALLEN else FsmState.DISARMED
        return self._go(new, Outcome.COMMAND)

    def reset(self) -> Reaction:
        """Clear a latched fall, the counters, the switch states and the debounce memory; disarmed."""
        self.counters = FsmCounters()
        self.switch_closed = {s: None for s in Switch}
        self._forget_timing()
        return self._go(FsmState.DISARMED, Outcome.COMMAND)

    def doubt(self, kind: FaultKind) -> Reaction:
        """A fault that leaves the machine unsure of who stands: count it, forget the timing memory (it
        may belong to another boot of the board), and, walking, go to ``SYNCING``."""
        if not kind.doubt:
            raise FsmError(f"doubt: {kind.name} is not a doubt")
        self._forget_timing()
        return self._fault(kind, FsmState.SYNCING if self._state.walking else None)

    def link_lost(self) -> Reaction:
        """The board link is lost: count a LINK_LOST fault; armed, hold ``LINK_LOST`` (both engaged)."""
        return self._fault(FaultKind.LINK_LOST, FsmState.LINK_LOST if self._state.armed else None)

    def link_up(self) -> Reaction:
        """The board link is back: from ``LINK_LOST``, ``SYNCING``. The timing memory is forgotten."""
        self._forget_timing()
        if self._state is not FsmState.LINK_LOST:
            return self._go(self._state, Outcome.COMMAND)
        return self._go(FsmState.SYNCING, Outcome.COMMAND)
