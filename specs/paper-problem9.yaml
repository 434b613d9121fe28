# Section 3 of "Robust Structured Controllers for Uncertain Piezoelectric Microactuators", with the
# PID of problem (9) exactly as printed: minimize the spectral abscissa of the Pade-2 model subject
# to b(G, K) >= 0.4 and ||W1 S|| <= 1. Every value below is the paper's; piezoctl computes the
# results (see docs/paper-comparison.md). Problem (9) is infeasible (the Bode integral makes
# ||W1 S|| <= 1 impossible with this W1): the run ends with exit code 1 and says why.
# specs/paper.yaml is the same design with the PID tuned for the paper's performance targets.
name: paper-problem9
seed: 1

plant:                       # eq. (10): the uncertain system G
  family: "k*(s+39850)/(s^2+a1*s+a0)*exp(-0.0002*s)"
  parameters:                # the parameter box theta = (k, a0, a1)
    k: [370, 450]
    a0: [2.01e7, 2.15e7]
    a1: [50, 65]
  central: {k: 410, a0: 2.08e7, a1: 57.5}   # "central model" used for the H-inf design

nominal:                     # eq. (11): desired model, reached through the shaping filter
  expression: "exp(-0.0002*s)/((0.005/3)*s+1)"

shaping:                     # eq. (12) and problem (13)
  family: "(s^2+alpha1*s+alpha0)/(kappa*(s+39850)*((0.005/3)*s+1))"
  parameters:                # "the same bounds as those of the uncertain system"
    kappa: [370, 450]
    alpha0: [2.01e7, 2.15e7]
    alpha1: [50, 65]
  compare: {kappa: 444.67, alpha0: 2.026e7, alpha1: 64.8}   # the paper's printed filter
  hka: {n_samples: 50, n_best: 3, alpha: 0.3, max_iter: 40}   # our budget (the paper gives
                             # HKA settings for the PID only); an SLSQP polish settles the end

weight:
  W1: "(s+628)/(s+0.628)"    # Section 3.2

pid:                         # problem (9), PID of eq. (2)
  objective: spectral_abscissa
  bounds:                    # search domain D
    kp: [0, 10]
    ki: [0, 10000]
    kd: [0, 10]
    tau: [1.0e-6, 1]
  margin_bound: 0.4          # "with max nu-gap = 0.4" (Section 3.2)
  pade_order: 2              # "2nd-order Pade approximation ... a 3rd-order model"
  hka: {n_samples: 50, n_best: 3, alpha: 0.3, max_iter: 100}
  compare: {kp: 3.82, ki: 4905, kd: 0, tau: 1.0e-6}   # eq. (14); tau is not printed

hinf:                        # augw(G, W1, [], []) + hinfsyn, G = central model
  pade_order: 2
  control_weight: 1.0e-3     # small W2 so that D12 has full rank (reported)
  compare: "18393587.592*(s^2+57.5*s+2.01e7)*(s^2+3e4*s+3e8)/((s+1.316e6)*(s+3.985e4)*(s+0.2245)*(s^2+2.501e4*s+3.216e9))"

performance:                 # "settling time <= 5 ms, steady-state error <= 0.1 %, no overshoot"
  settling_time: 5.0e-3
  settling_band: 0.02
  max_overshoot: 0.0
  steady_state_error: 1.0e-3

verify:
  n_random: 20
  t_final: 0.02
  dt: 2.5e-5

implementation:              # Section 3.3: the controller ran on a DSP board at 20 kHz
  sample_rate: 20000         # Hz
  method: matched            # pole-zero matching keeps F's zeros on the plant's resonance
                             # (tustin moves them by 20 rad/s; zoh and tustin prewarped at
                             # 39850 rad/s move them by about 1600 and 2400 rad/s)
  computation_delay: 0       # samples: "the dead-time t0 accounts for the controller sampling
                             # time" (Section 3.1), so the 0.2 ms already holds the board's
                             # latency; the ZOH's half period is simulated on top
  u_limits: [-150, 150]      # V (not in the paper: a usual bimorph amplifier range)
  anti_windup: clamp
  precision: float32
  reference: 20.0            # um: "a step reference of 20 um" (Section 3.3)
  rates: [5000, 10000, 20000, 40000]   # the rate sweep
