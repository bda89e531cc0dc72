# A fleet to plan: five training jobs on the three-area interconnection of three-area.yaml, each
# with the knob its owner really has. As requested, the fleet exceeds the 36 mHz limit on the
# north-south mode at north (atlas near 0.25 Hz resonance) and on the coastal mode at coastal
# (delta's second harmonic and boreal together). `advisor optimize fleet` finds the plan with the
# most throughput that fits, and says what each owner should change.
name: Fleet plan on the three-area interconnection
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
  - {name: north-south, frequency_hz: 0.25, damping_ratio: 0.06, between: [[north], [central, south]]}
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
  # gradient accumulation: T = g * 0.45 + 0.75 s; requested 7 steps -> T = 3.9 s, d = 0.81
  - name: atlas
    site: dakota
    gpu_model: H100
    gpus: 60000
    min_gpus: 40000
    priority: 1.0
    schedule: {kind: accumulation, micro_batch_s: 0.45, allreduce_s: 0.75, steps: [3, 14], requested_steps: 7}
  # three schedules the owner has benchmarked
  - name: boreal
    site: ohio
    gpu_model: B200
    gpus: 30000
    iteration_period_s: 1.8
    duty: 0.5
    priority: 1.0
    schedule:
      kind: options
      options:
        - {iteration_period_s: 2.3, duty: 0.6, throughput: 0.97}
        - {iteration_period_s: 1.2, duty: 0.42, throughput: 0.9}
  # fixed schedule, may be shrunk to half
  - {name: cirrus, site: texas, gpu_model: H100, gpus: 50000, min_gpus: 25000, iteration_period_s: 2.0, duty: 0.8}
  # may be slowed by padding its communication phase, up to 5 s
  - name: delta
    site: harbor
    gpu_model: B300
    gpus: 16000
    iteration_period_s: 3.3
    duty: 0.6
    priority: 2.0
    schedule: {kind: padding, max_iteration_period_s: 5.0}
  # a low-priority job that may be deferred
  - {name: echo, site: ohio, gpu_model: A100, gpus: 30000, min_gpus: 0, priority: 0.5, iteration_period_s: 4.0, duty: 0.85}
# What the remedies are ranked by, per day. Illustrative figures, to be replaced by the operator's
# own: a GPU-hour at a cloud rate, wholesale energy, and storage capital of about $300 per kW and
# $250 per kWh spread over seven years.
costs:
  currency: USD
  lost_throughput_per_gpu_hour: 2.00
  energy_per_mwh: 60.0
  storage_power_per_kw_day: 0.12
  storage_energy_per_kwh_day: 0.10
  storage_round_trip_efficiency: 0.9
