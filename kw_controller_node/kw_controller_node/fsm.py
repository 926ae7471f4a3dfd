"""The four-state knee-clutch controller of thesis section 4.1.3 (Fig. 4-5), as a pure state machine.

The machine waits, in this order, for the inside (inner pair) kneestrike, the inside heelstrike,
the outside (outer pair) kneestrike and the outside heelstrike, and then again. At each
kneestrike it engages the clutch of the pair that struck (locks its knee); at each heelstrike it
releases the clutch of the other pair, which becomes the new swing pair.

Input: ``(switch, closed, board timestamp in microseconds)``. Output: a :class:`Reaction`, with the
new clutch command when it changed. No clocks, threads or I/O: the caller owns them.

Rules (also in ``docs/board-protocol.md``):

* Only *closing* edges drive the machine: a knee switch closes when the knee straightens, a foot
  switch when the foot lands. Openings only update the reported switch state, so a board that
  reports held contacts and one that reports short pulses drive the machine alike.
* Debounce: a closing edge of a switch less than ``debounce_us`` after the last *accepted* closing
  edge of the same switch is a bounce: counted, otherwise ignored. The leading edge is acted on
  at once, because a late knee lock is what the thesis's robot suffered from. One closing is never
  debounced: the foot of the pair whose clutch is released (a foot on the ground with a free knee
  must be locked whatever the timing says).
* Faults (counted by kind), in a walking state that waits for the swing pair X, with Y in stance:

  - X's foot closes while waiting for X's knee: ``BENT_KNEE_LANDING``, the landing the model calls
    a fall (thesis section 3.1). Both clutches are engaged and the machine latches ``FALLEN``.
  - a knee switch closes that is not awaited (Y's knee, or X's knee again while waiting for X's
    heel): ``UNEXPECTED_KNEE``. The knee is engaged already; nothing changes.
  - Y's foot closes (the stance foot bounced or slipped and landed again): ``UNEXPECTED_FOOT``.
    Nothing changes: Y stays engaged.
  - a timestamp earlier than the previous one: ``CLOCK_BACKWARDS``. The board's clock restarted
    (a board reset); the debounce memory is cleared and the event is processed as usual, so no
    real event is lost. (Replayed or reordered frames are removed by the adapters' sequence
    numbers before they get here.)
  - :meth:`ClutchFsm.link_lost`: ``LINK_LOST``. Both clutches engaged, latched ``LINK_LOST``.

* Disarmed, fallen or link-lost, the command is :data:`SAFE_CLUTCHES` (both engaged) and switch
  events are counted as ignored. :meth:`arm` starts walking from a given state, :meth:`disarm`
  stops, :meth:`reset` clears a latched fault and the counters.

Invariant: a pair's clutch is released only at the accepted heelstrike of the other pair, whose
clutch is engaged at that moment; so the clutch of the pair that carries the robot is never
released. ``test/test_fsm_property.py`` checks this against an independent model of who stands.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Optional

from kw_sim_node.joints import LegPair

from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch


class FsmState(IntEnum):
    """States of the machine; 0..3 are the walking cycle of thesis Fig. 4-5, in order."""

    WAIT_INNER_KNEE = 0
    WAIT_INNER_HEEL = 1
    WAIT_OUTER_KNEE = 2
    WAIT_OUTER_HEEL = 3
    DISARMED = 4
    FALLEN = 5
    LINK_LOST = 6

    @property
    def walking(self) -> bool:
        """True for the four states of the walking cycle."""
        return self.value <= 3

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
    """Kinds of faults; values are stable (mirrored by message constants)."""

    BENT_KNEE_LANDING = 0
    UNEXPECTED_KNEE = 1
    UNEXPECTED_FOOT = 2
    CLOCK_BACKWARDS = 3
    LINK_LOST = 4


class Outcome(IntEnum):
    """What the machine did with one input."""

    ACCEPTED = 0  # the awaited closing edge: the machine advanced
    OPENED = 1  # an opening edge: state of the switch recorded, nothing else
    BOUNCE = 2  # a closing edge inside the debounce window
    IGNORED = 3  # disarmed or latched: recorded and counted only
    FAULT = 4  # see ``Reaction.fault``
    COMMAND = 5  # arm / disarm / reset / link_lost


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
    bounces: int = 0
    ignored: int = 0
    faults: int = 0
    faults_by_kind: dict[FaultKind, int] = field(default_factory=lambda: {k: 0 for k in FaultKind})


class FsmError(ValueError):
    """A request the machine refuses in its present state (the message says why)."""


class ClutchFsm:
    """The four-state clutch controller (see the module docstring for the rules).

    Args:
        start_state: the walking state :meth:`arm` starts from unless told otherwise.
        debounce_us: the debounce window in microseconds of board time (>= 0).
        armed: start armed (in ``start_state``) instead of disarmed.
    """

    def __init__(self, start_state: FsmState = FsmState.WAIT_INNER_KNEE, debounce_us: int = 5000,
                 armed: bool = False) -> None:
        start_state = FsmState(start_state)
        if not start_state.walking:
            raise FsmError(f"start_state must be a walking state (0..3), got {start_state.name}")
        if debounce_us < 0:
            raise FsmError(f"debounce_us must be >= 0, got {debounce_us}")
        self.start_state = start_state
        self.debounce_us = int(debounce_us)
        self.counters = FsmCounters()
        self.switch_closed: dict[Switch, Optional[bool]] = {s: None for s in Switch}
        self._last_close_us: dict[Switch, Optional[int]] = {s: None for s in Switch}
        self._last_t_us: Optional[int] = None
        self._state = FsmState.DISARMED
        if armed:
            self.arm()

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
        """True while walking (any of the four cycle states)."""
        return self._state.walking

    def _go(self, state: FsmState, outcome: Outcome, fault: Optional[FaultKind] = None,
            fell: bool = False) -> Reaction:
        before = self._state.command
        self._state = state
        after = state.command
        return Reaction(outcome, state, after if after != before else None, fault, fell)

    def _count_fault(self, kind: FaultKind) -> None:
        self.counters.faults += 1
        self.counters.faults_by_kind[kind] += 1

    def _fault(self, kind: FaultKind, state: Optional[FsmState] = None) -> Reaction:
        self._count_fault(kind)
        new = self._state if state is None else state
        return self._go(new, Outcome.FAULT, kind, fell=new is FsmState.FALLEN)

    def on_switch(self, switch: Switch, closed: bool, t_us: int) -> Reaction:
        """Feed one switch edge: ``switch`` is now ``closed`` (True) or open, at board time ``t_us``."""
        switch = Switch(switch)
        self.counters.events += 1
        if self._last_t_us is not None and t_us < self._last_t_us:
            self._count_fault(FaultKind.CLOCK_BACKWARDS)
            self._last_close_us = {s: None for s in Switch}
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
        if not self._state.walking:
            self.counters.ignored += 1
            return self._go(self._state, Outcome.IGNORED)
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

    def arm(self, start_state: Optional[FsmState] = None) -> Reaction:
        """Start walking in ``start_state`` (default: the constructor's). Only from DISARMED."""
        start = self.start_state if start_state is None else FsmState(start_state)
        if not start.walking:
            raise FsmError(f"arm: start_state must be a walking state (0..3), got {start.name}")
        if self._state is not FsmState.DISARMED:
            raise FsmError(f"arm: refused in state {self._state.name}; "
                           "only a disarmed machine can be armed (reset a latched fault first)")
        return self._go(start, Outcome.COMMAND)

    def disarm(self) -> Reaction:
        """Stop walking: both clutches engaged. A latched fault stays latched (reset clears it)."""
        new = self._state if self._state in (FsmState.FALLEN, FsmState.LINK_LOST) else FsmState.DISARMED
        return self._go(new, Outcome.COMMAND)

    def reset(self) -> Reaction:
        """Clear a latched fault, the counters, the switch states and the debounce memory; disarmed."""
        self.counters = FsmCounters()
        self.switch_closed = {s: None for s in Switch}
        self._last_close_us = {s: None for s in Switch}
        self._last_t_us = None
        return self._go(FsmState.DISARMED, Outcome.COMMAND)

    def link_lost(self) -> Reaction:
        """The board link is lost: count a LINK_LOST fault; when armed, latch LINK_LOST (both engaged)."""
        new = FsmState.LINK_LOST if self._state.walking else self._state
        return self._fault(FaultKind.LINK_LOST, new)
