# The knee clutches as they are, for both leg pairs, as reported by the board (or the simulator's board).

# indices of the arrays (same values as WalkerState.LEG_PAIR_*)
uint8 LEG_PAIR_INNER=0
uint8 LEG_PAIR_OUTER=1

# header.stamp: when the state was reported (host time, or sim time).
std_msgs/Header header

bool[2] engaged                 # per leg pair: true = clutch engaged (knee held straight)
uint32 command_sequence         # the board's sequence number of the last clutch command applied (the wire counts from 0)
uint64 board_time_us            # us, board time at which this state took effect
