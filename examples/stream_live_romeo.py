"""The real-time approach (Section 5) as a controller would run it: frames arrive one at a
time (here a BVH clip replayed at its own pace, or as fast as possible), each is retargeted
and pushed through Romeo's online limits, and the commands come out as they are final.

    python examples/stream_live_romeo.py [--seconds 2] [--pace realtime|fast]
"""

import argparse
import time

import numpy as np

from splinemotion.bvh import load_clip
from splinemotion.realtime import Stream, StreamSettings
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seconds", type=float, default=2.0)
parser.add_argument("--pace", choices=["realtime", "fast"], default="fast")
args = parser.parse_args()

robot = load_robot("romeo")
# (a live source would give one posture per mocap frame; the clip is retargeted up front)
motion = retarget(load_clip(None, 0.0, args.seconds), robot)
period = float(np.median(np.diff(motion.times)))
stream = Stream(robot, StreamSettings(limiter="joint"), frame_period=period)

began, commands = time.monotonic(), 0
for t, q in zip(motion.times, motion.angles):
    if args.pace == "realtime":
        time.sleep(max(0.0, began + (t - motion.times[0]) - time.monotonic()))
    final = stream.push(t, q)  # times, final_at, angles, velocities, accelerations
    commands += len(final.times)  # send these to the robot's joint controllers
stream.finish()

result = Result.of_motion(robot, stream.spline, motion)
check = verify(result, rate=1000.0)
print(f"{len(motion.times)} frames in, {commands} commands out; "
      f"{'limits hold at 1 kHz' if check.passed else 'LIMITS BROKEN'}")
raise SystemExit(0 if check.passed else 1)
