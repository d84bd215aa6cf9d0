# Baseline: MPC-CEM (DINO-WM's planner) on the same world model, no video guidance; one Push-T T=25 task.
nodes:
  sim_node:
    env: pusht
    horizon: 25
    episodes: 1
    exit_when_done: true
  planner_node:
    method: mpc_cem
