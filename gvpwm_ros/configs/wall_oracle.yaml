# Wall T=25, oracle plan, GVP-WM with the tuned preset (50/50 on the shipped T=25 set in 24 s per episode; the
# paper's settings, preset: paper, reach 17/20 in 142 s), shipped checkpoint wall_wm.pt, lockstep.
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
    preset: tuned
