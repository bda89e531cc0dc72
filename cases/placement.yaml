# Placement (schema v2): five training jobs on the three-area interconnection of fleet.yaml, each
# with the campuses it may run at (`sites`, its requested `site` first), and each campus with its
# capacities: the GPUs installed (capacity_gpus) and its grid connection (capacity_mw: its jobs'
# peak power, every GPU at TDP through the site's efficiency, plus its other load, base_load_mw).
# As requested, atlas at dakota sits on the north-south mode's band (3.9 s) and delta at harbor
# drives the coastal mode: the fleet exceeds the 36 mHz limit on both. Where every job must stay
# at its site, the best plan shrinks atlas and delta and slows boreal (92.1 % of the requested
# throughput); `advisor optimize placement` moves atlas to texas, on the mode's heavier side
# (alone there it drives north 15.7 mHz, not 36.1), which holds it only if cirrus makes room at
# dakota (texas has 100 000 GPUs), and delta to ohio, on the coastal mode's heavier side, whose
# 75 MW connection it nearly fills: every job at full size and schedule (100 %).
schema_version: 2
name: Placement on the three-area interconnection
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
  dakota: {area: north, efficiency: 0.92, capacity_gpus: 90000, capacity_mw: 95, base_load_mw: 6}
  ohio: {area: central, efficiency: 0.90, capacity_mw: 75, base_load_mw: 8}
  texas: {area: south, efficiency: 0.88, capacity_gpus: 100000}
  harbor: {area: coastal, efficiency: 0.93, capacity_gpus: 40000, capacity_mw: 40}
jobs:
  # fixed schedules: a job may move or shrink to its min_gpus
  - {name: atlas, site: dakota, sites: [dakota, texas], gpu_model: H100, gpus: 60000, min_gpus: 30000, iteration_period_s: 3.9, duty: 0.81}
  # three schedules the owner has benchmarked
  - name: boreal
    site: ohio
    sites: [ohio, texas]
    gpu_model: B200
    gpus: 30000
    iteration_period_s: 1.8
    duty: 0.5
    schedule:
      kind: options
      options:
        - {iteration_period_s: 2.3, duty: 0.6, throughput: 0.97}
        - {iteration_period_s: 1.2, duty: 0.42, throughput: 0.9}
  - {name: cirrus, site: texas, sites: [texas, dakota], gpu_model: H100, gpus: 50000, min_gpus: 25000, iteration_period_s: 2.0, duty: 0.8}
  - {name: delta, site: harbor, sites: [harbor, ohio], gpu_model: B300, gpus: 16000, min_gpus: 8000, iteration_period_s: 3.3, duty: 0.6, priority: 2.0}
  # a low-priority job that may be deferred
  - {name: echo, site: ohio, sites: [ohio, dakota], gpu_model: A100, gpus: 30000, min_gpus: 0, priority: 0.5, iteration_period_s: 4.0, duty: 0.85}
# Illustrative figures, as in fleet.yaml; move_per_gpu_day prices a GPU running away from its
# requested site (data transfer, a second copy of the checkpoint, the owner's own costs).
costs:
  currency: USD
  lost_throughput_per_gpu_hour: 2.00
  move_per_gpu_day: 1.50
  energy_per_mwh: 60.0
