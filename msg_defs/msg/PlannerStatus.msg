# What the planner did at one world-model step (one per answered observation), or, with
# solved false, only its counters (published when an input is rejected or a solve fails).
# Terms a method does not compute are 0.

# stamp: time of publishing (planner clock): right after the step's ActionCommand, or at the
# rejection.
std_msgs/Header header

# Task this status belongs to (solved false: the current task, empty before the first).
string task_id

# True: this status reports a solve; false: no solve, only the counters changed.
bool solved

# World-model step the solve was for, 0-based (0 for a rejection outside a solve).
uint32 step_index

# Planning method: planner_node's method parameter, "gvpwm", "mpc_cem", "mpc_gd" or "unipi".
string method

# Objective at the solution, unitless. gvpwm: cost_total = cost_video + cost_goal + cost_action
# (the weighted task cost; the dynamics multiplier and penalty terms are not in it);
# mpc_cem and mpc_gd: only cost_goal; unipi: none. A step that replays a stored plan (inside a
# chunk of K > 1 steps, open loop) reports 0 for the four costs and iterations 0.
float32 cost_total
# gvpwm: lambda_v x the distance of the predicted latents z_{t+1..T-1} to the video plan's.
float32 cost_video
# Distance of the final predicted latent to the goal latent (gvpwm: x lambda_g; mpc_cem: of
# the final mean plan's rollout; mpc_gd: of the final plan's).
float32 cost_goal
# gvpwm: lambda_r x the sum of the squared (normalised) actions of the remaining horizon.
float32 cost_action

# gvpwm: mean norm of the dynamics residuals c_t over the remaining horizon at the solution
# (latent units; 0 = the plan is exactly consistent with the world model); 0 for the others.
float32 dynamics_violation

# Wall-clock time of the planner's plan() call, seconds: encoding the history, the solve and
# any refinement (not the message conversion or the transport).
float32 solve_time_s

# Optimiser iterations used: gvpwm O_alm x I_alm gradient steps (the refinement not counted),
# mpc_cem its CEM iterations, mpc_gd its gradient steps, unipi 0.
uint32 iterations

# Rejections since the node started, cumulative: input messages (task, video_plan,
# observation, proprio) that were malformed or did not fit the task, and failed solves.
uint32 rejected_messages

# Reason of the most recent rejection; empty if none.
string last_rejection
