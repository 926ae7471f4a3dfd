# A discrete event of the walker's hybrid dynamics, stamped with its exact time.
#
# Published once per event, on a reliable topic. Angles and rates as in WalkerState
# (rad and rad/s, from the vertical: stance leg, swing thigh, swing shank).

uint8 KNEE_STRIKE=0    # the swing knee straightens; the knee locks (or, in clutch mode, the knee cap stops it)
uint8 HEEL_STRIKE=1    # the swing foot lands; the legs swap
uint8 FALL=2           # the walker fell: see reason
uint8 SCUFF=3          # the swing foot passed below the ground during the swing (a fall under the "fall" scuffing policy)

# leg pairs (same values as WalkerState.LEG_PAIR_*)
uint8 LEG_PAIR_INNER=0
uint8 LEG_PAIR_OUTER=1

# header.stamp: the exact time of the event (simulation time), not of a sample; frame_id "slope".
std_msgs/Header header

uint8 type             # one of KNEE_STRIKE, HEEL_STRIKE, FALL, SCUFF
uint8 leg_pair         # the pair that struck: the swing pair at a knee strike, the landing pair at a heel strike
uint32 step_index      # the step during which the event happened (heel strikes before it)
float64[3] q           # rad, the configuration at the event (before any leg swap)
float64[3] dq_pre      # rad/s, just before the collision
float64[3] dq_post     # rad/s, just after the collision (before any leg swap); equals dq_pre for FALL and SCUFF
float64 energy_lost    # J, kinetic energy lost in the collision (>= 0); 0 for FALL and SCUFF
string reason          # for FALL and SCUFF: why, in words (e.g. "heel strike with a bent knee"); empty otherwise
