scenario:
- paper
- random:0-2
method:
- oracle
- rcbf
- vrcbf
- dobcbf:0.1
amplitude_scale:
- 1.0
- 1.25
- 1.5
- 1.75
omega:
- 0.08
- 0.16
seed: 0
