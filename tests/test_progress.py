"""The console's progress: one line per epoch, averaged over seeds per algorithm and grid point; a live
display on a terminal."""

import io

import numpy as np
from rich.console import Console

from jtroac.loop import EpochRecord
from jtroac.progress import LiveProgress, ProgressLine, duration, for_output, progress_line
from jtroac.sweep import make_agents


def test_the_progress_line_averages_seeds_per_algorithm_and_grid_point():
    sweep = make_agents(("sac", "oac"), seeds=2, delta=(5.0, 10.0))
    summaries = {"eval_return": np.array([1.0, 3.0, 10.0, 20.0, 100.0, 300.0]),
                 "train_return": np.array([np.nan, np.nan, 1.0, np.nan, 2.0, 4.0])}
    line = progress_line(EpochRecord(0, 3, 1000, sweep, summaries, {"env_steps_per_s": 50.0}, []))
    assert line == ("epoch 1/3 | steps 1000 | sac eval 2.0 train - | oac-delta5 eval 15.0 train 1.0 | "
                    "oac-delta10 eval 200.0 train 3.0 | 50 env steps/s")


def record(epoch, sweep, eval_return, train_return, seconds):
    summaries = {"eval_return": np.asarray(eval_return), "train_return": np.asarray(train_return)}
    timing = {"env_steps_per_s": 2500.0, "epoch_seconds": seconds}
    return EpochRecord(epoch, 3, 1000 * (epoch + 1), sweep, summaries, timing, [])


def test_output_that_is_not_a_terminal_gets_plain_lines():
    lines = []
    display = for_output(3000, lines.append, console=Console(file=io.StringIO()))
    assert isinstance(display, ProgressLine)
    display(record(0, make_agents(("sac",), seeds=2), [1.0, 3.0], [0.5, 1.5], 4.0))
    assert lines == ["epoch 1/3 | steps 1000 | sac eval 2.0 train 1.0 | 2500 env steps/s"]


def test_a_terminal_gets_a_live_display_of_steps_speed_time_left_and_returns():
    screen = io.StringIO()
    display = for_output(3000, console=Console(file=screen, force_terminal=True, width=200, color_system=None))
    assert isinstance(display, LiveProgress)
    sweep = make_agents(("sac", "troac"), seeds=1)
    display(record(0, sweep, [10.0, 20.0], [1.0, 2.0], 6.0))
    display(record(1, sweep, [30.0, 40.0], [3.0, 4.0], 4.0))
    display.live.refresh()
    shown = screen.getvalue()
    display.close()
    # each epoch's line stays above the display
    assert "epoch 1/3 | steps 1000 | sac eval 10.0 train 1.0 | troac eval 20.0 train 2.0 | 2500 env steps/s" in shown
    assert "epoch 2/3 | steps 2000" in shown
    last = shown[shown.rindex("epoch 2/3"):]  # the display as it stands after the second epoch
    assert "2,000/3,000 steps" in last and "2,500 env steps/s" in last
    assert "left 0:00:05" in last  # one epoch left, at the mean 5 s of the two so far
    assert "sac: eval 30.0 train 3.0  troac: eval 40.0 train 4.0" in last


def test_durations_read_as_hours_minutes_seconds():
    assert [duration(s) for s in (0, 59.6, 61, 3600 * 2 + 5)] == ["0:00:00", "0:01:00", "0:01:01", "2:00:05"]
