# A planning task: the environment, its start and its goal. Published latched by sim_node,
# once per episode (the same task_id with a new stamp is a new episode).

# stamp: time the task was issued; frame_id empty.
std_msgs/Header header

# Id of the task, "<env>_T<horizon>_<seed>" (e.g. "pusht_T25_2525000"; video_node finds the
# expert segment by it); every other message of the episode echoes it.
string task_id

# Environment name: "pusht" or "wall".
string env

# Planning horizon T, in world-model steps.
uint32 horizon

# Environment steps per world-model step (actions per ActionCommand; 5 for both envs).
uint32 frameskip

# Image of the goal state, rgb8, the size of the observations (frame "camera", no goal
# marker drawn). The goal state itself is not sent: the simulator keeps it for its success test.
sensor_msgs/Image goal_image

# The env's full start state, env units; empty if absent (the planners do not use it).
# pusht (7): agent x, y, block x, y (body origin), block angle (rad), agent vx, vy (units/s),
#   in the 512 x 512 arena's units;
# wall (2): dot x, y, pixels of the 65 x 65 world.
float64[] start_state

# Wall: wall_x (centre of the middle wall), door_y (centre of its door), pixels; empty for
# Push-T or if absent.
float64[] layout
