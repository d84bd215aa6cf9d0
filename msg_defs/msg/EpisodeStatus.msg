# State of the running episode, published by sim_node after every model step, at the
# start of an episode and whenever a counter changes (e.g. a rejected command). The errors
# and success are of the state after the latest env step: the status at the start, before
# any step, reads 0 and false.

# stamp: time of publishing (sim_node's clock).
std_msgs/Header header

# Task this episode runs.
string task_id

# World-model steps executed so far.
uint32 step_index

# All T model steps are executed: this status is the episode's result. Success does not end
# an episode early, and an aborted one (a message on reset) never reports done.
bool done

# The env's success test on the current state: Push-T position_error < 20 and
# angle_error_rad < pi/9; Wall position_error < 4.5.
bool success

# The position error the success test uses, env units. Push-T: the joint norm over agent
# and block positions, ||goal[:4] - state[:4]|| (agent x, y, block x, y; arena units), not
# the block's distance alone. Wall: the dot's distance to the goal, pixels.
float32 position_error

# Push-T: absolute wrapped difference of block and goal angle, radians in [0, pi] (0 for Wall).
float32 angle_error_rad

# Push-T: area of the block's T inside the goal pose's T over the T's area, in [0, 1];
# reported, not part of the success test (0 for Wall).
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
