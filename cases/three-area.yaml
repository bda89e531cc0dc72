# A stylised three-area interconnection with a coastal pocket: two inter-area modes, four sites,
# five concurrent training jobs of several GPU models. Not a real system; the numbers are chosen
# to be typical of a large interconnection (modes at 0.1-0.7 Hz, 5-10 % damping,
# tens of GW s per area) and to exercise what the two-area paper does not: several modes, an area
# that one mode does not reach, sites in either group of a mode, lines of different jobs that
# coincide, the even-duty and d = 0.8 vanished harmonics.
name: Three-area interconnection with a coastal pocket
nominal_frequency_hz: 60
max_deviation_mhz: 36
rule: envelope
harmonics: 10
scan_periods_s: [1.0, 10.0]
areas:
  north: {kinetic_energy_gws: 45.0}
  central: {kinetic_energy_gws: 70.0}
  south: {kinetic_energy_gws: 38.0}
  coastal: {kinetic_energy_gws: 9.0}
modes:
  # north swings against central and south together; the coastal pocket does not take part
  - {name: north-south, frequency_hz: 0.25, damping_ratio: 0.06, between: [[north], [central, south]]}
  # the coastal pocket against central; north and south do not take part
  - {name: coastal, frequency_hz: 0.62, damping_ratio: 0.045, between: [[coastal], [central]]}
observe: [north, central, south, coastal]
gpu_models:
  B300: {tdp_w: 1100, idle_w: 160}
sites:
  dakota: {area: north, efficiency: 0.92}
  ohio: {area: central, efficiency: 0.90}
  texas: {area: south, efficiency: 0.88}
  harbor: {area: coastal, efficiency: 0.93}
jobs:
  - {name: atlas, site: dakota, gpu_model: H100, gpus: 60000, iteration_period_s: 3.9, duty: 0.75}
  - {name: boreal, site: ohio, gpu_model: B200, gpus: 30000, iteration_period_s: 1.8, duty: 0.5}
  - {name: cirrus, site: texas, gpu_model: H100, gpus: 50000, iteration_period_s: 2.0, duty: 0.8}
  - {name: delta, site: harbor, gpu_model: B300, gpus: 16000, iteration_period_s: 3.3, duty: 0.6}
  - {name: echo, site: ohio, gpu_model: A100, gpus: 30000, iteration_period_s: 4.0, duty: 0.85}
