# The clutch controller's state machine (thesis section 4.1.3, Fig. 4-5) and its counters.

# fsm_state: the switch the machine waits for next
uint8 WAIT_INNER_KNEESTRIKE=0
uint8 WAIT_INNER_HEELSTRIKE=1
uint8 WAIT_OUTER_KNEESTRIKE=2
uint8 WAIT_OUTER_HEELSTRIKE=3
uint8 FALLEN=4                 # a fault reaction (a fall) stopped the cycle; reset to start again
uint8 LINK_LOST=5              # armed, the board link is lost: both clutches engaged; syncing when it is back
uint8 SYNCING=6                # armed, both clutches engaged, waiting for a heel strike to know which pair stands
uint8 DISARMED=7               # both clutches engaged, switches ignored; /controller/arm to start

# indices of clutch_engaged (same values as WalkerState.LEG_PAIR_*)
uint8 LEG_PAIR_INNER=0
uint8 LEG_PAIR_OUTER=1

# header.stamp: when this state was published.
std_msgs/Header header

uint8 fsm_state                # one of the constants above
bool armed                     # false: the machine ignores switches and commands nothing
bool link_up                   # true while the board link is alive (heartbeats arriving)
string board                   # the board adapter in use: "serial", "can" or "sim"
bool[2] clutch_engaged         # per leg pair, the clutch state last commanded
uint32 switch_events           # switch events accepted since reset
uint32 bounces_filtered        # switch transitions dropped by the debounce window
uint32 faults                  # every fault the machine answered (lost events, restarts, lost links, falls, ...)
uint32 falls                   # faults that were judged a fall (e.g. a bent-knee landing)
uint32 steps                   # completed heel strikes in order
uint32 bad_frames              # frames from the board that failed to decode (CRC, framing)
uint32 frames_rejected         # decoded frames not believed (stale, replayed, duplicate, wrong boot, ...), by reason in /diagnostics
uint32 events_lost             # switch events the board numbered that never arrived
string last_fault              # the last fault, in words; empty if none
float64 last_latency           # s, from the last switch event (board time) to its clutch command written to the board; NaN if none
