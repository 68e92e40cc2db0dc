"""Record the controllers' torques on a recorded closed loop, for the 1e-9 N·m check.

Usage: python benchmarks/record_torques.py OUT.npz

Records the default DMD-MPC's 10 s closed loop under pushes (twip.bench.record_closed_loop),
then replays its states through the default DMD-MPC, the offset-free design (the
disturbance observer around it), the LQR and the whole-body MPC, and saves the recording and
every controller's torques. tests/test_compiled_tick.py replays the same states with the
current code and compares.
"""

import sys
import warnings

import numpy as np

from twip.bench import record_closed_loop
from twip.bench_tick import replay_controllers

if __name__ == "__main__":
    warnings.simplefilter("ignore", RuntimeWarning)
    recording = record_closed_loop()
    torques = replay_controllers(recording)
    np.savez_compressed(sys.argv[1], time=recording.time, states=recording.states,
                        x_ref=recording.x_ref, **torques)
