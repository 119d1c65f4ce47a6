scenario:
- paper
- random:0-2
method:
- cbf
- dcbf:0.1
- rcbf
amplitude_scale:
- 0.25
- 0.5
- 1.0
- 1.5
- 2.0
omega:
- 0.08
- 0.16
seed:
- 0
- 1
