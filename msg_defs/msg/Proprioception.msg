# The agent's proprioception at one observation, published by sim_node (or any camera
# + robot-state publisher) next to the sensor_msgs/Image observation it belongs to.

# stamp: the same stamp as the observation image (planner_node pairs the two by it);
# frame_id: "world".
std_msgs/Header header

# Task the observation belongs to (matches Task.task_id).
string task_id

# World-model steps executed before this observation was taken (0 at the start,
# Task.horizon at the end of the episode); the step the planner plans for.
uint32 step_index

# The proprioceptive vector in env units, as the env's observe() returns it:
# Push-T: agent x, y (units of the 512 arena), vx, vy (units/s); Wall: dot x, y (pixels).
float64[] values
