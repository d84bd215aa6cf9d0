# Wall T=25, oracle plan, GVP-WM (paper settings for Wall: gamma 1.5), shipped checkpoint wall_wm.pt, lockstep.
nodes:
  sim_node:
    env: wall
    horizon: 25
    episodes: 1
    exit_when_done: true
  video_node:
    source: oracle
  planner_node:
    method: gvpwm
