# Talos, the bundled CMU 05_01 clip, the filtering approach with half the torque limits (the
# paper's Fig. 6 setting). Run: splinemotion run configs/talos_filter.yaml
robot: talos
motion:
  bvh: bundled
retarget:
  mode: feasible        # the reference within the angle limits and capsule model (default);
                        # raw: the paper's Theta(n), outside Talos' range where the dancer is
  hand_position: 10.0   # the scaled hand position's weight against the arm directions' 1
limits:
  torque_scale: 0.5
collision: default
approach: filter
filter:
  mode: sweep           # every limit together, point by point; "paper": Section 3's filters
  rate: 20              # control points per second (null: chosen by the error detector)
  fixed_end: false      # open end (Fig. 5); true pins the first/last three control points
  preview: true         # sweep: track the torque-aware preview, not the reference itself
  velocity_check: peak  # paper mode: eq. (5), for all t; "mid" is the paper's eq. (4)
  fraction: 0.5         # paper mode: iterative soft limits, eq. (9)
  passes: 46
output: ../out/talos_filter
