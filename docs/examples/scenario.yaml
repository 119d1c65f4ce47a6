# A scenario of your own: gym.make("AUVObstacle-v0", scenario="docs/examples/scenario.yaml"),
# or --scenario docs/examples/scenario.yaml on paper and compare, or a sweep's `scenario`.
# Positions in metres, earth-fixed NED (z points down); angles in radians.
# tests/test_docs.py loads this file with auv_gym.scenario.make_scenario.
name: corridor                  # default: the file's name
start: [0.0, 0.0, 0.0, 0.0]     # eta_A = (x, y, z, psi), at rest
goal: [10.0, 0.0, 1.0]          # B
goal_heading: 0.0               # psi_B for the planner's cost (default: the start's heading)
obstacles:                      # spheres: centre and radius
  - {center: [3.0, 0.3, 0.5], radius: 0.8}
  - {center: [6.0, -0.6, 0.5], radius: 0.7}
  - {center: [7.5, 1.5, 1.0], radius: 0.6}
duration: 120.0                 # s per run of paper, compare and sweep (gym.make: max_episode_steps)
goal_tolerance: 0.2             # m from B that counts as reaching it
min_clearance: 0.1              # m that start and goal must keep from every surface (checked)
heading_weight: 1.0             # weight of (psi - psi_B)^2 in the planner's stage cost
