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
# (no normalisation), executed one per env step. len(actions) == num_actions * action_dim.
# Push-T and Wall: relative moves in [-1, 1] (the simulator clips to it). Push-T: the PD
# target goes to the agent's position + 100 x action, clipped to [15, 497] per axis; Wall: the
# dot moves 2 x action pixels, stopped by walls. See docs/interfaces.md.
float32[] actions
