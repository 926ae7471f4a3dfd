# One transition of one of the robot's four contact switches, as reported by the board.
#
# The knee switch of a pair closes when that pair's knees straighten (knee strike); the foot
# switch of a pair closes when that pair's feet land (heel strike).

uint8 SWITCH_INNER_KNEE=0
uint8 SWITCH_INNER_FOOT=1
uint8 SWITCH_OUTER_KNEE=2
uint8 SWITCH_OUTER_FOOT=3

# header.stamp: when this host received the event; frame_id: the board's name.
std_msgs/Header header

uint8 switch_id        # one of SWITCH_*
bool closed            # true: the switch closed (contact made); false: it opened
uint64 board_time_us   # us, the board's own clock at the transition (monotonic, arbitrary origin)
uint32 sequence        # the board's sequence number of switch events; a gap means lost events
