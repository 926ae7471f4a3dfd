# One motion-capture frame projected to the walker's sagittal plane, with derivatives.
#
# Link angles are absolute, from the true vertical, positive when the link's lower end is ahead of
# its upper end (the model's convention, thesis Fig. 3-1), in the walking plane found by the
# projection. NaN marks a value that the data do not give (a gap in the markers).

uint8 LINK_OUTER_THIGH=0
uint8 LINK_OUTER_SHANK=1
uint8 LINK_INNER_THIGH=2     # the two inner legs are one link, as in the thesis
uint8 LINK_INNER_SHANK=3
uint8 LINK_HIP_BAR=4         # the bar joining the hips: its angle from the vertical in the walking plane

# header.stamp: the capture time of the frame (replay start + frame time); frame_id: "mocap_sagittal".
std_msgs/Header header

uint32 frame_index           # the frame's number in the export (Vicon's Frame column)
string source                # the file the frame came from
float64[5] q                 # rad, link angles, indexed by LINK_*
float64[5] dq                # rad/s, filtered first derivatives
float64[5] ddq               # rad/s^2, filtered second derivatives
float64 plane_rotation       # rad, the rotation about the vertical that took the data into the walking plane
