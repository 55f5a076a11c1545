"""The console's progress line: one line per epoch, averaged over seeds per algorithm and grid point."""

import numpy as np

from jtroac.loop import EpochRecord
from jtroac.progress import progress_line
from jtroac.sweep import make_agents


def test_the_progress_line_averages_seeds_per_algorithm_and_grid_point():
    sweep = make_agents(("sac", "oac"), seeds=2, delta=(5.0, 10.0))
    summaries = {"eval_return": np.array([1.0, 3.0, 10.0, 20.0, 100.0, 300.0]),
                 "train_return": np.array([np.nan, np.nan, 1.0, np.nan, 2.0, 4.0])}
    line = progress_line(EpochRecord(0, 3, 1000, sweep, summaries, {"env_steps_per_s": 50.0}, []))
    assert line == ("epoch 1/3 | steps 1000 | sac eval 2.0 train nan | oac-delta5 eval 15.0 train 1.0 | "
                    "oac-delta10 eval 200.0 train 3.0 | 50 env steps/s")
