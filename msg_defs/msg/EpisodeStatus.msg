# State of the running episode, published by sim_node after every model step, at the
# start of an episode and whenever a counter changes (e.g. a rejected command).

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

# Input messages (action commands) rejected since the node started, cumulative: malformed,
# for another task or of the wrong size.
uint32 rejected_messages

# Reason of the most recent rejection; empty if none.
string last_rejection

# Commands dropped as stale, cumulative: lockstep, answering an observation other than the latest;
# real time, older than the node's stale_steps (counted, not executed).
uint32 stale_commands

# Real-time mode, cumulative: env steps executed with a held action (the latest
# command's last action) because no fresh command had arrived; 0 in lockstep.
uint32 held_actions
