# State of the running episode, published by sim_node after every command.

# stamp: simulation time of the status.
std_msgs/Header header

# Task this episode runs.
string task_id

# World-model steps executed so far.
uint32 step_index

# The episode has ended (success, horizon reached or aborted).
bool done

# The goal was reached (the env's own success criterion).
bool success

# Euclidean distance of the tracked position (Push-T: the block, Wall: the
# agent) to the goal position, in the env's own position units.
float32 position_error

# Absolute angle difference object vs goal, radians in [0, pi] (0 for Wall).
float32 angle_error_rad

# Push-T: fraction of the goal region covered by the block, in [0, 1]
# (0 where the env does not define it, e.g. Wall).
float32 coverage
