# One end-face measurement of the cross-laser locator, as ~/result's JSON gives it, typed.
# Frame: header.frame_id (the left camera optical frame); metres.
std_msgs/Header header
bool ok                           # false: refused, with the reason in error
string error
# the face: origin at its centre, z along the outward normal, x the camera x projected onto the face
geometry_msgs/Pose pose
geometry_msgs/Vector3 normal      # the outward face normal (unit)
float64 radius                    # m
string part                       # part-table entry ('' when none matched)
string method                     # laser | laser+rim
float64 score                     # quality score 0..1 (below the grasp node's min_score: not picked)
string[] flags                    # quality flags
float64 skew_gap                  # m between the two stripes' 3-D lines (calibration health)
float64 time_ms                   # pipeline time
