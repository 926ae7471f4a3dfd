# The simulated (or estimated) state of the kneed walker at one instant.
#
# Angles follow the model of the thesis (Fig. 3-1): absolute link angles measured from the true
# vertical (gravity), positive when the link's lower end is ahead of its upper end, the walker
# moving towards +x, downhill. Index 0 is the stance leg (one straight link, foot to hip), index 1
# the swing thigh, index 2 the swing shank. The robot's joint angles are on /joint_states.

# phase: which dynamics govern the walker now
uint8 PHASE_UNLOCKED=0   # three-link swing, the swing knee free (from heel strike to knee strike)
uint8 PHASE_LOCKED=1     # two-link swing, the swing knee locked (from knee strike to heel strike)
uint8 PHASE_FALLEN=2     # the walker has fallen; q and dq are frozen at the fall

# leg pairs of the robot
uint8 LEG_PAIR_INNER=0   # the two inner legs, kinematically one link
uint8 LEG_PAIR_OUTER=1   # the two outer legs

# header.stamp: the instant this state describes (simulation time, exact); header.frame_id:
# "slope", the frame whose x axis runs down the slope through the first stance foot.
std_msgs/Header header

uint8 phase            # one of PHASE_*
uint8 stance_pair      # one of LEG_PAIR_*: the pair whose foot is on the ground
float64[3] q           # rad: stance leg, swing thigh, swing shank, from the vertical
float64[3] dq          # rad/s: time derivatives of q

float64 kinetic_energy     # J
float64 potential_energy   # J, gravity, relative to the first stance foot's height
float64 total_energy       # J, kinetic + potential; constant between collisions

uint32 step_index              # heel strikes since the last reset
float64 stance_foot_position   # m, the stance foot's distance along the slope (frame x)
float64 stance_foot_height     # m, the stance foot's height above the nominal slope line (rough terrain; 0 on a plane)
