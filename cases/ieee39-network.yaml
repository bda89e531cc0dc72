# IEEE 39-bus on its own dynamic model (ANDES's ieee39/ieee39_full.xlsx: GENROU machines,
# TGOV1N governors, IEEEX1 exciters, IEEEST stabilisers), screened on the network's frequency
# response (grid: model: network; needs the extra advisor[network]).
#
# The areas and modes below are the two-area reduction `advisor modes` finds on that model (its
# inter-area mode, 0.641 Hz, the nine New England machines against bus 39; E on each machine's
# own rating); `advisor screen --two-area` screens on them, `advisor screen` on the network.
# Written by
#   advisor modes ieee39/ieee39_full.xlsx --write-case cases/ieee39-network.yaml --template T
# from a template with the sites and jobs below (the provenance block records the model).
#
# Four 150 000-GPU H100 campuses (100 MW swing each) at load buses 12 and 16, and two held out
# of the validation's main sweep at buses 3 and 24: reports/ieee39-network-validation/.
name: IEEE 39-bus on its ANDES dynamic model
nominal_frequency_hz: 60.0
max_deviation_mhz: 50.0
rule: line
harmonics: 10
scan_periods_s:
- 1.0
- 10.0
areas:
  buses_30_31_32_33_34_35_36_37_38:
    kinetic_energy_gws: 30.742469
  buses_39:
    kinetic_energy_gws: 59.95
modes:
- name: inter-area-0.641hz
  frequency_hz: 0.641414
  damping_ratio: 0.185242
  between:
  - - buses_30_31_32_33_34_35_36_37_38
  - - buses_39
sites:
  bus12:
    area: buses_30_31_32_33_34_35_36_37_38
    efficiency: 0.9
    bus: 12
  bus16:
    area: buses_30_31_32_33_34_35_36_37_38
    efficiency: 0.9
    bus: 16
  bus3:
    area: buses_30_31_32_33_34_35_36_37_38
    efficiency: 0.9
    bus: 3
  bus24:
    area: buses_30_31_32_33_34_35_36_37_38
    efficiency: 0.9
    bus: 24
jobs:
- name: frontier
  site: bus12
  gpu_model: H100
  gpus: 150000
  iteration_period_s: 2.5
  duty: 0.8
  priority: 1.0
  start_s: 0.0
  phase_s: 0.0
- name: second
  site: bus16
  gpu_model: H100
  gpus: 150000
  iteration_period_s: 4.0
  duty: 0.8
  priority: 1.0
  start_s: 0.0
  phase_s: 0.0
- name: held-out-3
  site: bus3
  gpu_model: H100
  gpus: 150000
  iteration_period_s: 3.2
  duty: 0.7
  priority: 1.0
  start_s: 0.0
  phase_s: 0.0
- name: held-out-24
  site: bus24
  gpu_model: H100
  gpus: 150000
  iteration_period_s: 6.5
  duty: 0.6
  priority: 1.0
  start_s: 0.0
  phase_s: 0.0
grid:
  model: network
  case: ieee39/ieee39_full.xlsx
  observe_buses:
  - 12
  - 16
  - 3
  - 24
provenance:
  model: ieee39/ieee39_full.xlsx
  sha256: 9c2048dc94201ee48ffe816de65d53831fa1f4b0e7fdf32f24c50f1017edcfe5
  operating_point: ANDES power flow in 4 iterations, load 5856.4 MW
  tool: ANDES 2.0.0, advisor modes
  inertia: E = H S_n on each machine's own rating
