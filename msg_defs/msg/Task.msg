# A planning task: the environment, its start and its goal. Published latched.

# stamp: time the task was issued.
std_msgs/Header header

# Unique id of the task (e.g. "pusht-0007"); every other message echoes it.
string task_id

# Environment name: "pusht" or "wall".
string env

# Planning horizon T, in world-model steps.
uint32 horizon

# Environment steps per world-model step (actions per ActionCommand).
uint32 frameskip

# Image of the goal state, rgb8, the size of the observations.
sensor_msgs/Image goal_image

# Optional: the env's full start state vector (env units); empty if absent.
float64[] start_state

# Optional: Wall's wall/door layout parameters; empty for Push-T or if absent.
float64[] layout
