scenario: random:10-39
method: rcbf,vrcbf,dobcbf:0.1
amplitude_scale: '1.5'
