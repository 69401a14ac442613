# The real-time approach (Section 5) on Talos: the bundled CMU clip pushed frame by frame
# through the joint limiter (angle and velocity hard, torque at 5 points per period plus the
# stopping continuation, one QP per control point). `splinemotion stream` does the same from
# the command line and writes the commands as CSV.
robot: talos
motion:
  bvh: bundled
approach: stream
stream:
  limiter: joint          # paper | eq19 | joint | horizon (plans to rest: closer where
                          # torque binds, ~300 ms per point on Talos: not real time)
  latency: 0.0            # s of frames held back for the horizon limiter to plan with
  rate: 20.0              # control points per second
  drive_rate: 200.0       # commands per second
  decomposition: redundant  # redundant (Fig. 9) | two_redundant (Fig. 10)
  velocity_check: hull    # hull (for all t) | knots (eq. 3)
  torque_points: 5
  collision: true         # keep the default capsule model apart (~10 ms per control point)
output: ../out/talos_stream
