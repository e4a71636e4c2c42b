# One loop-closure verification between two keyframes, accepted or rejected.
# Every verification is published, so rejections can be inspected and tuned.

# stamp: when the verification finished; frame_id: the odometry/map frame the keyframes live in.
std_msgs/Header header

# Keyframe ids as assigned by the registrar (0-based, in arrival order) and their scan stamps.
uint32 source_id
uint32 target_id
builtin_interfaces/Time source_stamp
builtin_interfaces/Time target_stamp

# T_target_source: maps points of the source keyframe into the target keyframe frame.
# (ROS field names must be lower case, hence the "t_".)
geometry_msgs/Transform t_target_source

# Row-major 6x6 covariance of t_target_source over (x, y, z, rot_x, rot_y, rot_z),
# translations in m, rotations in rad about the fixed axes, as in geometry_msgs/PoseWithCovariance.
float64[36] covariance

# Mean predicted overlap score of the points of each cloud, in [0, 1].
float32 source_overlap
float32 target_overlap

# Correspondences that agree with t_target_source, and their share of all tested correspondences.
uint32 inlier_count
float32 inlier_ratio

# Refinement quality: fitness = share of source points with a target neighbour within the
# refinement distance, in [0, 1]; rmse of those neighbour distances, in m.
float32 fitness
float32 rmse

# accepted: the transform passed all checks. reason: empty when accepted, otherwise why not.
bool accepted
string reason
