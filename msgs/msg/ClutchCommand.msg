# The knee clutches the controller wants engaged, for both leg pairs at once.
#
# A command carries the whole desired state, so a lost command is repaired by the next one.

# indices of the arrays (same values as WalkerState.LEG_PAIR_*)
uint8 LEG_PAIR_INNER=0
uint8 LEG_PAIR_OUTER=1

# header.stamp: when the command was issued (host time, or sim time under use_sim_time).
std_msgs/Header header

uint32 sequence                 # the controller's command counter
bool[2] engage                  # per leg pair: true = clutch engaged (knee locked), false = released
uint64 trigger_board_time_us    # us, board time of the switch event that caused the command; 0 if none
uint32 trigger_sequence         # board sequence number of that switch event; 0 if none
