name: synthetic fleet of 100 jobs (seed 0)
max_deviation_mhz: 50.0
rule: envelope
harmonics: 10
areas:
  west:
    kinetic_energy_gws: 60.0
  east:
    kinetic_energy_gws: 90.0
  south:
    kinetic_energy_gws: 40.0
  hydro:
    kinetic_energy_gws: 15.0
modes:
- name: east-west
  frequency_hz: 0.22
  damping_ratio: 0.05
  between:
  - - west
  - - east
    - south
- name: south
  frequency_hz: 0.41
  damping_ratio: 0.07
  between:
  - - south
  - - east
- name: hydro
  frequency_hz: 0.63
  damping_ratio: 0.04
  between:
  - - hydro
  - - west
    - east
observe:
- west
- east
- south
- hydro
sites:
  site0:
    area: west
    efficiency: 0.9
  site1:
    area: east
    efficiency: 0.9
  site2:
    area: south
    efficiency: 0.9
  site3:
    area: hydro
    efficiency: 0.9
jobs:
- name: job000
  site: site3
  gpu_model: A100
  gpus: 21000
  iteration_period_s: 1.369
  duty: 0.31
- name: job001
  site: site1
  gpu_model: H100
  gpus: 33000
  iteration_period_s: 9.215
  duty: 0.66
- name: job002
  site: site3
  gpu_model: A100
  gpus: 26000
  iteration_period_s: 9.416
  duty: 0.79
- name: job003
  site: site2
  gpu_model: A100
  gpus: 1000
  iteration_period_s: 8.717
  duty: 0.32
- name: job004
  site: site3
  gpu_model: A100
  gpus: 34000
  iteration_period_s: 8.769
  duty: 0.62
- name: job005
  site: site0
  gpu_model: H100
  gpus: 12000
  iteration_period_s: 4.804
  duty: 0.32
- name: job006
  site: site0
  gpu_model: H100
  gpus: 1000
  iteration_period_s: 6.825
  duty: 0.67
- name: job007
  site: site2
  gpu_model: B200
  gpus: 16000
  iteration_period_s: 9.975
  duty: 0.89
- name: job008
  site: site1
  gpu_model: A100
  gpus: 39000
  iteration_period_s: 7.196
  duty: 0.53
- name: job009
  site: site2
  gpu_model: B200
  gpus: 6000
  iteration_period_s: 7.493
  duty: 0.62
- name: job010
  site: site1
  gpu_model: H200
  gpus: 17000
  iteration_period_s: 9.005
  duty: 0.86
- name: job011
  site: site1
  gpu_model: A100
  gpus: 15000
  iteration_period_s: 6.144
  duty: 0.49
- name: job012
  site: site2
  gpu_model: A100
  gpus: 21000
  iteration_period_s: 4.525
  duty: 0.83
- name: job013
  site: site1
  gpu_model: H200
  gpus: 10000
  iteration_period_s: 6.609
  duty: 0.35
- name: job014
  site: site1
  gpu_model: B200
  gpus: 17000
  iteration_period_s: 3.154
  duty: 0.83
- name: job015
  site: site3
  gpu_model: H100
  gpus: 3000
  iteration_period_s: 4.025
  duty: 0.39
- name: job016
  site: site3
  gpu_model: H200
  gpus: 36000
  iteration_period_s: 3.076
  duty: 0.33
- name: job017
  site: site3
  gpu_model: A100
  gpus: 17000
  iteration_period_s: 2.787
  duty: 0.35
- name: job018
  site: site2
  gpu_model: A100
  gpus: 36000
  iteration_period_s: 7.048
  duty: 0.42
- name: job019
  site: site1
  gpu_model: B200
  gpus: 38000
  iteration_period_s: 4.286
  duty: 0.36
- name: job020
  site: site2
  gpu_model: A100
  gpus: 31000
  iteration_period_s: 4.963
  duty: 0.87
- name: job021
  site: site3
  gpu_model: H100
  gpus: 20000
  iteration_period_s: 4.827
  duty: 0.67
- name: job022
  site: site1
  gpu_model: B200
  gpus: 25000
  iteration_period_s: 5.14
  duty: 0.75
- name: job023
  site: site3
  gpu_model: H200
  gpus: 20000
  iteration_period_s: 5.764
  duty: 0.77
- name: job024
  site: site0
  gpu_model: H200
  gpus: 12000
  iteration_period_s: 7.4
  duty: 0.86
- name: job025
  site: site2
  gpu_model: H100
  gpus: 5000
  iteration_period_s: 7.561
  duty: 0.86
- name: job026
  site: site2
  gpu_model: B200
  gpus: 35000
  iteration_period_s: 8.773
  duty: 0.89
- name: job027
  site: site0
  gpu_model: B200
  gpus: 39000
  iteration_period_s: 2.339
  duty: 0.88
- name: job028
  site: site1
  gpu_model: B200
  gpus: 16000
  iteration_period_s: 5.32
  duty: 0.44
- name: job029
  site: site3
  gpu_model: B200
  gpus: 33000
  iteration_period_s: 9.312
  duty: 0.46
- name: job030
  site: site1
  gpu_model: A100
  gpus: 27000
  iteration_period_s: 9.379
  duty: 0.32
- name: job031
  site: site1
  gpu_model: B200
  gpus: 30000
  iteration_period_s: 6.529
  duty: 0.32
- name: job032
  site: site3
  gpu_model: A100
  gpus: 13000
  iteration_period_s: 7.822
  duty: 0.61
- name: job033
  site: site0
  gpu_model: B200
  gpus: 38000
  iteration_period_s: 1.595
  duty: 0.8
- name: job034
  site: site2
  gpu_model: H100
  gpus: 27000
  iteration_period_s: 4.873
  duty: 0.88
- name: job035
  site: site1
  gpu_model: H100
  gpus: 23000
  iteration_period_s: 3.33
  duty: 0.45
- name: job036
  site: site0
  gpu_model: B200
  gpus: 9000
  iteration_period_s: 2.121
  duty: 0.47
- name: job037
  site: site0
  gpu_model: B200
  gpus: 24000
  iteration_period_s: 5.987
  duty: 0.79
- name: job038
  site: site0
  gpu_model: A100
  gpus: 19000
  iteration_period_s: 4.716
  duty: 0.79
- name: job039
  site: site1
  gpu_model: B200
  gpus: 26000
  iteration_period_s: 9.632
  duty: 0.52
- name: job040
  site: site0
  gpu_model: A100
  gpus: 10000
  iteration_period_s: 8.635
  duty: 0.39
- name: job041
  site: site2
  gpu_model: B200
  gpus: 17000
  iteration_period_s: 9.19
  duty: 0.33
- name: job042
  site: site2
  gpu_model: B200
  gpus: 32000
  iteration_period_s: 8.468
  duty: 0.31
- name: job043
  site: site1
  gpu_model: H100
  gpus: 15000
  iteration_period_s: 1.708
  duty: 0.69
- name: job044
  site: site2
  gpu_model: H200
  gpus: 39000
  iteration_period_s: 9.494
  duty: 0.38
- name: job045
  site: site2
  gpu_model: H100
  gpus: 35000
  iteration_period_s: 1.535
  duty: 0.53
- name: job046
  site: site1
  gpu_model: H200
  gpus: 13000
  iteration_period_s: 9.788
  duty: 0.77
- name: job047
  site: site1
  gpu_model: H100
  gpus: 13000
  iteration_period_s: 3.429
  duty: 0.82
- name: job048
  site: site2
  gpu_model: B200
  gpus: 7000
  iteration_period_s: 4.099
  duty: 0.9
- name: job049
  site: site2
  gpu_model: A100
  gpus: 13000
  iteration_period_s: 2.644
  duty: 0.83
- name: job050
  site: site1
  gpu_model: B200
  gpus: 11000
  iteration_period_s: 9.626
  duty: 0.86
- name: job051
  site: site2
  gpu_model: B200
  gpus: 30000
  iteration_period_s: 8.746
  duty: 0.45
- name: job052
  site: site2
  gpu_model: H100
  gpus: 5000
  iteration_period_s: 7.432
  duty: 0.4
- name: job053
  site: site2
  gpu_model: A100
  gpus: 16000
  iteration_period_s: 9.192
  duty: 0.64
- name: job054
  site: site2
  gpu_model: A100
  gpus: 30000
  iteration_period_s: 5.734
  duty: 0.61
- name: job055
  site: site0
  gpu_model: H200
  gpus: 4000
  iteration_period_s: 9.837
  duty: 0.64
- name: job056
  site: site1
  gpu_model: H100
  gpus: 22000
  iteration_period_s: 9.804
  duty: 0.65
- name: job057
  site: site3
  gpu_model: B200
  gpus: 13000
  iteration_period_s: 2.688
  duty: 0.7
- name: job058
  site: site2
  gpu_model: H100
  gpus: 27000
  iteration_period_s: 6.42
  duty: 0.88
- name: job059
  site: site2
  gpu_model: H100
  gpus: 3000
  iteration_period_s: 5.5
  duty: 0.75
- name: job060
  site: site1
  gpu_model: H100
  gpus: 28000
  iteration_period_s: 1.566
  duty: 0.74
- name: job061
  site: site1
  gpu_model: H200
  gpus: 4000
  iteration_period_s: 4.556
  duty: 0.82
- name: job062
  site: site0
  gpu_model: H200
  gpus: 24000
  iteration_period_s: 7.893
  duty: 0.85
- name: job063
  site: site3
  gpu_model: H200
  gpus: 6000
  iteration_period_s: 1.662
  duty: 0.34
- name: job064
  site: site0
  gpu_model: B200
  gpus: 27000
  iteration_period_s: 5.469
  duty: 0.4
- name: job065
  site: site2
  gpu_model: H200
  gpus: 27000
  iteration_period_s: 3.862
  duty: 0.73
- name: job066
  site: site0
  gpu_model: H200
  gpus: 30000
  iteration_period_s: 8.107
  duty: 0.36
- name: job067
  site: site2
  gpu_model: H100
  gpus: 24000
  iteration_period_s: 2.775
  duty: 0.78
- name: job068
  site: site3
  gpu_model: H200
  gpus: 21000
  iteration_period_s: 2.646
  duty: 0.88
- name: job069
  site: site3
  gpu_model: H100
  gpus: 33000
  iteration_period_s: 5.331
  duty: 0.79
- name: job070
  site: site1
  gpu_model: A100
  gpus: 31000
  iteration_period_s: 9.223
  duty: 0.34
- name: job071
  site: site2
  gpu_model: A100
  gpus: 34000
  iteration_period_s: 4.436
  duty: 0.5
- name: job072
  site: site2
  gpu_model: B200
  gpus: 15000
  iteration_period_s: 5.37
  duty: 0.55
- name: job073
  site: site3
  gpu_model: H100
  gpus: 36000
  iteration_period_s: 1.781
  duty: 0.73
- name: job074
  site: site1
  gpu_model: B200
  gpus: 39000
  iteration_period_s: 3.901
  duty: 0.78
- name: job075
  site: site3
  gpu_model: A100
  gpus: 10000
  iteration_period_s: 4.261
  duty: 0.55
- name: job076
  site: site1
  gpu_model: A100
  gpus: 24000
  iteration_period_s: 4.663
  duty: 0.3
- name: job077
  site: site0
  gpu_model: H200
  gpus: 30000
  iteration_period_s: 8.667
  duty: 0.38
- name: job078
  site: site1
  gpu_model: A100
  gpus: 12000
  iteration_period_s: 9.836
  duty: 0.81
- name: job079
  site: site3
  gpu_model: H100
  gpus: 17000
  iteration_period_s: 9.817
  duty: 0.88
- name: job080
  site: site1
  gpu_model: A100
  gpus: 21000
  iteration_period_s: 9.225
  duty: 0.59
- name: job081
  site: site3
  gpu_model: H100
  gpus: 35000
  iteration_period_s: 7.314
  duty: 0.48
- name: job082
  site: site1
  gpu_model: B200
  gpus: 24000
  iteration_period_s: 1.845
  duty: 0.53
- name: job083
  site: site2
  gpu_model: B200
  gpus: 3000
  iteration_period_s: 5.286
  duty: 0.56
- name: job084
  site: site2
  gpu_model: H200
  gpus: 13000
  iteration_period_s: 2.104
  duty: 0.86
- name: job085
  site: site2
  gpu_model: H200
  gpus: 28000
  iteration_period_s: 8.414
  duty: 0.84
- name: job086
  site: site2
  gpu_model: A100
  gpus: 20000
  iteration_period_s: 7.403
  duty: 0.64
- name: job087
  site: site0
  gpu_model: H100
  gpus: 34000
  iteration_period_s: 5.789
  duty: 0.79
- name: job088
  site: site2
  gpu_model: B200
  gpus: 12000
  iteration_period_s: 2.539
  duty: 0.54
- name: job089
  site: site1
  gpu_model: A100
  gpus: 31000
  iteration_period_s: 4.953
  duty: 0.65
- name: job090
  site: site3
  gpu_model: H100
  gpus: 13000
  iteration_period_s: 3.521
  duty: 0.41
- name: job091
  site: site2
  gpu_model: B200
  gpus: 35000
  iteration_period_s: 6.08
  duty: 0.59
- name: job092
  site: site2
  gpu_model: B200
  gpus: 38000
  iteration_period_s: 7.265
  duty: 0.5
- name: job093
  site: site0
  gpu_model: A100
  gpus: 8000
  iteration_period_s: 7.073
  duty: 0.52
- name: job094
  site: site2
  gpu_model: H200
  gpus: 25000
  iteration_period_s: 2.794
  duty: 0.61
- name: job095
  site: site3
  gpu_model: A100
  gpus: 1000
  iteration_period_s: 2.47
  duty: 0.83
- name: job096
  site: site0
  gpu_model: B200
  gpus: 2000
  iteration_period_s: 3.002
  duty: 0.63
- name: job097
  site: site2
  gpu_model: H200
  gpus: 1000
  iteration_period_s: 7.417
  duty: 0.73
- name: job098
  site: site3
  gpu_model: A100
  gpus: 30000
  iteration_period_s: 1.663
  duty: 0.45
- name: job099
  site: site2
  gpu_model: H100
  gpus: 23000
  iteration_period_s: 4.548
  duty: 0.9
