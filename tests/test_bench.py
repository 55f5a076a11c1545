"""The benchmark's trace summary (experiments/bench.py), on a hand-written profile."""

import pytest
from jax.profiler import ProfileData

from bench import kernel_summary, markdown  # experiments/ is on the path: conftest.py

# Two vector steps on one GPU stream: loop_fusion 3 us twice, gemm 1 us once; an "XLA Ops" line
# (a summary line of the same kernels) and a host plane that must not be counted.
TRACE = """
planes { name: "/device:GPU:0"
  lines { name: "Stream #13(Compute)"
    events { metadata_id: 1 offset_ps: 0 duration_ps: 3000000 }
    events { metadata_id: 2 offset_ps: 5000000 duration_ps: 1000000 }
    events { metadata_id: 1 offset_ps: 9000000 duration_ps: 3000000 } }
  lines { name: "XLA Ops" events { metadata_id: 1 duration_ps: 9000000 } }
  event_metadata { key: 1 value { id: 1 name: "loop_fusion" } }
  event_metadata { key: 2 value { id: 2 name: "gemm" } } }
planes { name: "/host:CPU"
  lines { name: "python" events { metadata_id: 1 duration_ps: 50000000 } }
  event_metadata { key: 1 value { id: 1 name: "train_steps" } } }
"""


def test_kernel_summary_counts_stream_kernels_of_the_gpu_only():
    summary = kernel_summary(ProfileData.from_text_proto(TRACE), wall_s=14e-6, vector_steps=2)
    assert summary["kernels_per_vector_step"] == 1.5
    assert summary["mean_kernel_us"] == pytest.approx(7 / 3)
    assert summary["device_busy_fraction"] == pytest.approx(7 / 14)
    assert [(k["name"], k["count"]) for k in summary["top_kernels"]] == [("loop_fusion", 2), ("gemm", 1)]
    assert summary["top_kernels"][0]["share"] == pytest.approx(6 / 7)


def test_kernel_summary_of_a_trace_without_gpu_events_is_empty_and_says_so():
    host_only = TRACE[TRACE.index('planes { name: "/host:CPU"'):]
    assert kernel_summary(ProfileData.from_text_proto(host_only), wall_s=1.0, vector_steps=2) == {}
    row = {"part": "profile x", "wall_s": 1.0, "vector_steps": 2, "env_steps_per_agent": 2}
    assert "holds no GPU kernel events" in markdown([row])
    gpu = dict(row, **kernel_summary(ProfileData.from_text_proto(TRACE), wall_s=1.0, vector_steps=2))
    assert "| `loop_fusion` | 2 | 85.7 % |" in markdown([gpu])


def test_every_ceiling_variant_steps_the_env_and_an_unknown_one_is_refused():
    from bench import VARIANTS, ceiling

    # pendulum: the same code paths as MJX at no compile cost; no episode ends within 5 steps,
    # so every variant must reach the raw env's final observations
    results = [ceiling("pendulum", 3, "brax", steps=5, variant=variant) for variant in VARIANTS]
    assert [r["part"] for r in results] == ["ceiling b3 brax"] + [f"ceiling b3 brax, {v}" for v in VARIANTS[1:]]
    assert all(r["env_steps_per_s"] > 0 for r in results)
    assert [r["final_obs_sum"] for r in results] == pytest.approx([results[0]["final_obs_sum"]] * len(VARIANTS))
    start = ceiling("pendulum", 3, "brax", steps=1)["final_obs_sum"]
    assert start != pytest.approx(results[0]["final_obs_sum"])  # the env did move
    with pytest.raises(ValueError, match="ceiling variant must be one of none, every step"):
        ceiling("pendulum", 3, "brax", steps=5, variant="two vmaps")
