# make demo: one Push-T task (the first of the shipped T=25 set) with the oracle video plan, GVP-WM on the shipped
# checkpoint (gvpwm_ros/checkpoints/pusht_wm.pt) with the preset tuned for it (gvpwm_ros.planning.config.tuned_config:
# MSE video alignment, lambda_v = 1000, 100 Adam steps per MPC step, the refinement ranked over 5 model steps, the
# gradient compiled, which takes 6-40 s when the planner is built; results/eval/test/REPORT.md has its success
# and planning time on the test tasks).
# preset: paper runs the paper's Appendix C configuration.
# Lockstep; the graph stops when the episode ends.
#   gvpwm launch pusht_demo --record bags/demo && gvpwm analyze bags/demo
nodes:
  sim_node:
    env: pusht
    mode: lockstep
    horizon: 25
    task_index: 0
    episodes: 1
    exit_when_done: true
  video_node:
    source: oracle
  planner_node:
    method: gvpwm
    preset: tuned
    prepare: pusht:25  # build (and compile) the planner before sim_node starts
