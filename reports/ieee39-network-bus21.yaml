# Issue 13's acceptance study (reports/validate-network.sh): a 25 MW square wave (37 500 H100,
# d = 0.8) at bus 21 beside a 150 000-GPU campus there, on ANDES's IEEE 39-bus dynamic model.
# The network is linearised about the case with both jobs' mean draw at bus 21
# ((150 000 + 37 500) x (0.8 x 700 + 0.2 x 100) / 0.9 W = 120.8 MW, constant power), and the
# simulation swings the probe's wave about that same mean.
name: IEEE 39-bus, 25 MW at bus 21 beside a campus
max_deviation_mhz: 50.0
rule: line
harmonics: 10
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
  bus21:
    area: buses_30_31_32_33_34_35_36_37_38
    efficiency: 0.9
    bus: 21
jobs:
- name: campus
  site: bus21
  gpu_model: H100
  gpus: 150000
  iteration_period_s: 2.5
  duty: 0.8
- name: probe
  site: bus21
  gpu_model: H100
  gpus: 37500
  iteration_period_s: 3.0
  duty: 0.8
grid:
  model: network
  case: ieee39/ieee39_full.xlsx
  observe_buses:
  - 21
  - 12
  - 16
