# One world-model step's chunk of environment actions, planner -> simulator.

# stamp: time of publishing (planner clock).
std_msgs/Header header

# Stamp of the observation (sensor_msgs/Image header.stamp) this command answers;
# header.stamp - observation_stamp is the planner's latency.
builtin_interfaces/Time observation_stamp

# Task this command belongs to (matches Task.task_id).
string task_id

# World-model step this chunk executes, 0-based.
uint32 step_index

# Dimension of one raw env action (Push-T and Wall: 2).
uint32 action_dim

# Number of env actions in the chunk (normally the task's frameskip).
uint32 num_actions

# The raw env actions, row-major num_actions x action_dim, in env units
# (no normalisation). len(actions) == num_actions * action_dim.
float32[] actions
