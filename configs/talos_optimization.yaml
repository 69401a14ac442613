# Talos, the first 3 s of the bundled clip, the optimization approach (the banded interior
# point) with half the torque limits. Run: splinemotion run configs/talos_optimization.yaml
robot: talos
motion:
  bvh: bundled
  duration: 3.0
limits:
  torque_scale: 0.5
approach: optimization
optimization:
  rate: 20                  # control points per second
  velocity_mode: guaranteed # bounds on the derivative control points: holds for all t
  torque_points: null       # torque constrained at each knot and 2 more points per period
                            # (null: the solver's own; ipopt: 1 more) ...
  torque_margin: 0.03       # ... within 0.97 x the limit there (room for the peaks between
                            # them: fewer re-solves) ...
  lazy_rounds: 6            # ... plus where the 1 kHz re-check finds a violation
  lazy_reach: 10            # later rounds re-solve the control points this near to what
                            # they add, the rest held (0: the whole curve every round)
  solver: interior          # the banded interior point; or ipopt (CasADi + IPOPT, the
                            # reference: with all four limits 2-13x slower, the same optima
                            # on 35 of 36 CMU runs, bench/README.md)
  tolerance: 1.0e-4         # IPOPT tol (1e-6: 5-10x the iterations for < 0.3 % RMS)
  progress: false           # interior: iteration, objective, worst row violation, elapsed
                            # on one updating line (stderr)
  weight: 30.0              # w of objective (13): the hands' squared distance from the
                            # performer's, against the angles' (0: objective 12 alone;
                            # notebooks/weight_w.ipynb)
  collision: true           # the capsule model's contacts as hard constraints (false: 10x
                            # faster or more, and no self-collision guarantee)
  contact_lookahead: 0.005  # m: pairs this near on the first round's start curves are
                            # constrained from the first round
output: ../out/talos_optimization
hierarchy:
  levels: 0                 # 1: the periods where the knots, not the limits, hold the
                            # error get twice the control points and are re-solved
  coarse_levels: null       # solves at rate / 2, / 4 ... first, each re-solved whole at
                            # the next rate from its curve; null: the solver's own
                            # (interior 1: 1.6x faster at 10 s; ipopt 0: bench/README.md)
  error_threshold: 0.05     # eq. (11) on the reference clipped to the angle limits, rad
  fir_taps: 9               # linear-phase FIR of the knot-density detector (eqs. 14-15)
  fir_cutoff: 6.0           # Hz
