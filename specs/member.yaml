# Another path through the method (Section 2.5): the nominal model is a member of the family (its
# central plant), no shaping filter, and the margin bound is the worst-case nu-gap of the family
# around that member (pid.margin_bound: auto). The weight keeps |W1| < 1 at high frequency, so
# ||W1 S|| <= 1 is attainable (the paper's W1 is not, see docs/paper-comparison.md).
name: member
seed: 3

plant:
  family: "k*(s+39850)/(s^2+a1*s+a0)*exp(-0.0002*s)"
  parameters:
    k: [370, 450]
    a0: [2.01e7, 2.15e7]
    a1: [50, 65]

nominal:
  member: central

weight:
  W1: "(0.5*s+60)/(s+0.06)"   # |W1(0)| = 1000, |W1(j inf)| = 0.5, crossing 1 near 70 rad/s

pid:
  bounds: {kp: [0, 2], ki: [0, 2000], kd: [0, 1.0e-3], tau: [1.0e-6, 1.0e-2]}
  margin_bound: auto
  window: 0.03               # simulated window of a candidate (the modal envelope covers the rest)
  pade_order: 2
  hka: {n_samples: 50, n_best: 3, alpha: 0.3, max_iter: 100}

hinf:
  enabled: false

performance:
  settling_time: 0.05
  settling_band: 0.02
  max_overshoot: 5.0
  steady_state_error: 1.0e-3

verify:
  n_random: 10
  t_final: 0.1
  dt: 2.0e-5
