# An example sweep file: `auv-safe sweep --file docs/sweep/example.yaml --out results/mismatch`
# Every key is a factor (one value or a list; the grid is their product) or a setting (one
# value). `auv-safe sweep --help` and agents/sweep/grid.py list them with their ranges.
scenario: [paper, random:0-3]       # the paper's layout and the layouts drawn from seeds 0-3
method: [cbf, dcbf:0.1, rcbf, scripted+filter]
period: [40, 80]                    # s; or omega (rad/s), not both
seed: 0-1
map_center_error: 0.05              # m, one value for every cell
duration: 120                       # s per episode (default: the scenario's)
hold_at_goal: true                  # keep going at B, as `auv-safe paper` does
filter_method: rcbf                 # the CBF of scripted+filter
# a list of cells, crossed with the grid above: here, the plant against its model
cells:
  - {}                              # the nominal plant
  - {inertia: 1.2, damping: 0.8}
  - {buoyancy: 1.05}
