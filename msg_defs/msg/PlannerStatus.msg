# What the planner did at one world-model step (one per solve), or, with solved false,
# only its counters (published when an input is rejected).

# stamp: time the solve finished.
std_msgs/Header header

# Task this status belongs to.
string task_id

# True: this status reports a solve; false: no solve, only the counters changed.
bool solved

# World-model step the solve was for, 0-based.
uint32 step_index

# Planning method, e.g. "gvpwm", "cem", "gd", "inverse_dynamics".
string method

# Objective at the solution: total and its terms (unitless, as in the planner's
# cost: cost_total = weighted sum of the terms below).
float32 cost_total
# Distance of the predicted latents to the video plan's latents.
float32 cost_video
# Distance of the final predicted latent to the goal latent.
float32 cost_goal
# Action regulariser (magnitude / smoothness of the actions).
float32 cost_action

# Mean norm of the dynamics residuals c_t over the horizon at the solution
# (latent units; 0 = the plan is exactly consistent with the world model).
float32 dynamics_violation

# Wall-clock time of the solve, in seconds.
float32 solve_time_s

# Optimiser iterations used.
uint32 iterations

# Input messages rejected so far (malformed or for another task), cumulative.
uint32 rejected_messages

# Reason of the most recent rejection; empty if none.
string last_rejection
