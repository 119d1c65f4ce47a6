# The safety envelope beyond the design current: the default sweep's layouts and periods,
# the current from the paper's amplitude to 1.75x, the paper's robust planner (rcbf), its
# look-ahead form (vrcbf), a disturbance-observer baseline (dobcbf) and the oracle, which
# says where a collision was unavoidable (about a minute and a half an episode).
#   auv-safe sweep --file docs/examples/envelope.yaml --out docs/envelope
scenario: [paper, random:0-2]
method: [oracle, rcbf, vrcbf, dobcbf:0.1]
amplitude_scale: [1.0, 1.25, 1.5, 1.75]
omega: [0.08, 0.16]
seed: 0
