# The IEEE 39-bus two-area reduction (cases/ieee39.yaml) with an uncertain mode: its frequency
# known to lie within 0.58-0.66 Hz and its damping within 2-5 % (damping ratios are known to a
# few points at best and move with dispatch). The screen and the plan hold for every mode in
# that box: each spectral line is screened at the box's worst mode for it
# (advisor.grid.worst_case_mode: the least damping, f_k^2 = f^2 (1 - 2 zeta^2) clipped to the
# interval). A job of 40 000 H100s at T = 2.5 s, whose second harmonic (0.8 Hz) and fundamental
# (0.4 Hz) lie either side of the box.
name: IEEE 39-bus, uncertain mode
nominal_frequency_hz: 60
max_deviation_mhz: 50
rule: envelope
harmonics: 10
scan_periods_s: [1.0, 10.0]
areas:
  new_england: {kinetic_energy_gws: 28.27}
  new_york: {kinetic_energy_gws: 50.0}
modes:
  - name: inter-area
    frequency_hz: [0.58, 0.66]
    damping_ratio: [0.02, 0.05]
    between: [[new_england], [new_york]]
observe: [new_england]
sites:
  bus12: {area: new_england, efficiency: 0.9}
jobs:
  - name: frontier
    site: bus12
    gpu_model: H100
    gpus: 60000
    iteration_period_s: 1.6
    duty: 0.8
    min_gpus: 10000
    schedule: {kind: padding, max_iteration_period_s: 2.6}
