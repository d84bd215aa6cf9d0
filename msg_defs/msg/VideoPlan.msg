# A generated (or oracle) video plan: the frames the planner should follow.
# Published latched (transient local, depth 1) by video_node.

# stamp: time the plan was made; frame_id: camera frame of the images.
std_msgs/Header header

# Task this plan belongs to (matches Task.task_id).
string task_id

# Where the frames come from: "oracle" (expert rollout), "mb5" (video model),
# "teleport" (start and goal only), "file" (read from disk), ...
string source

# Environment steps between two consecutive frames (>= 1).
uint32 frame_stride

# The frames in time order, all the same size, encoding rgb8.
# frames[0] is the start observation, frames[-1] the goal. Length N >= 1.
sensor_msgs/Image[] frames
