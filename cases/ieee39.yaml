# IEEE New England 39-bus system: the paper's seed case study (Sec. IV).
#
# Two-area reduction of the one inter-area mode (0.60 Hz, generators 2-10 against generator 1,
# the New York equivalent at bus 39); kinetic energies from the classic machine inertias
# (Table II: E1 = 28.27 GW s, E2 = 50.0 GW s, so E_eq = 18.06 GW s and B = 0.639).
# The paper sweeps the modal damping over 0.03, 0.05 and 0.10: each value is one mode here, so
# every job is screened against all three (they are alternatives, not modes that add).
# A 100 000-GPU H100 cluster at bus 12, d = 0.8, scheduled on resonance (T = 1/f_k).
name: IEEE 39-bus, seed case study
nominal_frequency_hz: 60
max_deviation_mhz: 50          # just inside the Eastern Interconnection FTL of 54 mHz (BAL-001-2)
rule: line                     # the paper's harmonic-extended screen
harmonics: 10
scan_periods_s: [1.0, 10.0]
areas:
  new_england: {kinetic_energy_gws: 28.27}   # generators 2-10
  new_york: {kinetic_energy_gws: 50.0}       # generator 1 (bus 39)
modes:
  - {name: inter-area-z0.03, frequency_hz: 0.60, damping_ratio: 0.03, between: [[new_england], [new_york]]}
  - {name: inter-area-z0.05, frequency_hz: 0.60, damping_ratio: 0.05, between: [[new_england], [new_york]]}
  - {name: inter-area-z0.10, frequency_hz: 0.60, damping_ratio: 0.10, between: [[new_england], [new_york]]}
observe: [new_england]
sites:
  bus12: {area: new_england, efficiency: 0.9}
jobs:
  - {name: frontier, site: bus12, gpu_model: H100, gpus: 100000, iteration_period_s: 1.6666667, duty: 0.8}
