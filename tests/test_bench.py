"""The benchmark (experiments/bench.py): its trace summary on a hand-written profile, its option
checks, and its parts on tiny cases."""

import pytest
from jax.profiler import ProfileData

import jtroac
import bench  # experiments/ is on the path: conftest.py
from bench import kernel_summary, markdown, op_phases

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


# Kernels of one vector step, with the HLO instruction that launched each: one gemm kernel
# serves the critic (learner) and the physics; the fusion's kernel, once without its hlo_op,
# is known by its name; a copy names no known instruction. The GPU's traces intern hlo_op as a
# reference to a stat metadata's name (ref_value), as the first event does.
PHASED_TRACE = """
planes { name: "/device:GPU:0"
  lines { name: "Stream #13(Compute)"
    events { metadata_id: 1 duration_ps: 4000000 stats { metadata_id: 9 ref_value: 10 } }
    events { metadata_id: 1 duration_ps: 2000000 stats { metadata_id: 9 str_value: "loop_fusion.2" } }
    events { metadata_id: 2 duration_ps: 1000000 stats { metadata_id: 9 str_value: "fusion.3" } }
    events { metadata_id: 2 duration_ps: 500000 }
    events { metadata_id: 3 duration_ps: 1000000 } }
  event_metadata { key: 1 value { id: 1 name: "gemm" } }
  event_metadata { key: 2 value { id: 2 name: "fusion_3" } }
  event_metadata { key: 3 value { id: 3 name: "memcpy" } }
  stat_metadata { key: 9 value { id: 9 name: "hlo_op" } }
  stat_metadata { key: 10 value { id: 10 name: "dot.7" } } }
"""
HLO = """
ENTRY %main {
  %dot.7 = f32[256,256]{1,0} custom-call(%a, %b), metadata={op_name="jit(train_steps)/while/body/closed_call/vmap(learner)/cond/Critic/dot_general" source_file="x.py"}
  loop_fusion.2 = f32[3]{0} fusion(%c), kind=kLoop, metadata={op_name="jit(train_steps)/while/body/vmap(physics)/vmap()/add"}
  ROOT %fusion.3 = f32[3]{0} fusion(%d), kind=kLoop, metadata={op_name="jit(train_steps)/while/body/vmap(jit(_normal))/mul"}
}
"""


def test_op_phases_reads_the_outermost_named_scope_of_each_instruction():
    assert op_phases(HLO) == {"dot.7": "learner", "loop_fusion.2": "physics", "fusion.3": "other"}
    # without metadata: a fusion takes its fused computation's phase; anything else its operands'
    # named phase ("other" operands do not outvote it)
    fused = """
%fused_computation.4 (p: f32[3]) -> f32[3] {
  %p = f32[3]{0} parameter(0)
  ROOT %n = f32[3]{0} negate(%p), metadata={op_name="jit(f)/vmap(search)/neg"}
}

ENTRY %main {
  %a = f32[3]{0} add(%x, %y), metadata={op_name="jit(f)/vmap(policy)/add"}
  %b = f32[3]{0} copy(%a), metadata={op_name="jit(f)/while/body"}
  %fusion.4 = f32[3]{0} fusion(%b), kind=kLoop, calls=%fused_computation.4
  ROOT %mm = f32[3]{0} fusion(%a, %b), kind=kCustom, calls=%fused_computation.5
}
"""
    phases = op_phases(fused)
    assert (phases["fusion.4"], phases["mm"], phases["b"]) == ("search", "policy", "other")
    assert op_phases('%x = f32[] add(%a), metadata={op_name="jit(f)/vmap(physics_like)/researcher"}') == {"x": "other"}


def test_kernel_summary_attributes_kernel_time_to_phases_through_hlo_ops():
    summary = kernel_summary(ProfileData.from_text_proto(PHASED_TRACE), wall_s=17e-6, vector_steps=1,
                             phases=op_phases(HLO))
    by_phase = {p["phase"]: p for p in summary["phases"]}
    assert list(by_phase) == ["learner", "physics", "other", "unattributed"]  # by time
    assert by_phase["learner"]["ms_per_vector_step"] == pytest.approx(4e-3)
    assert by_phase["physics"]["share"] == pytest.approx(2 / 8.5)
    assert by_phase["other"]["kernels_per_vector_step"] == 2  # fusion.3, by hlo_op and by name
    assert sum(p["kernels_per_vector_step"] for p in summary["phases"]) == 5
    # the gemm kernel counted apart for each phase it served
    assert [(k["name"], k["phase"], k["count"]) for k in summary["top_kernels"]][:2] == [("gemm", "learner", 1),
                                                                                       ("gemm", "physics", 1)]
    table = markdown([{"part": "profile x", "wall_s": 18e-6, "vector_steps": 1, "env_steps_per_agent": 1, **summary}])
    assert "| learner | 0.004 | 1 | 47.1 % |" in table and "| `gemm` | physics | 1 | 23.5 % |" in table


def test_every_phase_of_a_vector_step_is_named_in_the_compiled_program():
    from bench import jtroac_args

    config, agents = jtroac_args("pendulum", "troac", 1, num_envs=2, utd=1, batch=8, epoch_steps=4, warmup=2, epochs=1)
    phases = op_phases(jtroac.compile_epoch(config, agents, evaluation=False).train_steps.as_text())
    counts = {phase: list(phases.values()).count(phase) for phase in jtroac.program.PHASES}
    assert all(counts.values()), counts
    assert counts["learner"] > counts["physics"]  # the critics' and actor's updates are most of the program


def test_jtroac_args_makes_one_agent_per_algorithm_and_seed_of_the_sweep():
    from bench import jtroac_args

    config, agents = jtroac_args("pendulum", "sac,oac,troac", 5, num_envs=2, utd=1, batch=8, epoch_steps=4,
                                 warmup=2, epochs=3, gamma=0.997, normalize_observations=True)
    assert [a.name for a in agents] == [f"{algo}-seed{seed}" for algo in ("sac", "oac", "troac") for seed in range(5)]
    assert (config.num_envs, config.batch_size, config.epoch_steps, config.total_steps) == (2, 8, 4, 12)
    assert config.normalize_observations and agents[0].hparams.gamma == 0.997


def test_jtroac_runs_at_brax_hopper_settings_are_the_preset_and_cannot_drift_from_brax(monkeypatch):
    settings = bench.hopper_settings()
    config, agents = bench.jtroac_args("hopper", "sac", 1, epoch_steps=128_000, epochs=12, **settings)
    assert config == jtroac.preset_config("brax-hopper")
    hp = agents[0].hparams
    assert (hp.gamma, hp.lr_actor, hp.lr_critic, hp.reward_scale) == (0.997, 6e-4, 6e-4, 30.0)
    # Brax's trainer takes BRAX_HOPPER: a preset that no longer matches it is refused, even by --check
    monkeypatch.setattr(bench, "BRAX_HOPPER", dict(bench.BRAX_HOPPER, discounting=0.99, min_replay_size=4096))
    message = ("preset brax-hopper is not the run of Brax's BRAX_HOPPER: warmup: 8192 against 4096; "
               "gamma: 0.997 against 0.99")
    with pytest.raises(ValueError, match=message):
        bench.hopper_settings()
    with pytest.raises(ValueError, match=message):
        bench.main(["--check"])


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


def test_xla_variants_are_options_that_xla_takes():
    import jax
    import jax.numpy as jnp
    from bench import XLA_VARIANTS

    for options in XLA_VARIANTS.values():  # XLA checks every option's value, on any backend
        assert jax.jit(lambda x: x + 1).lower(jnp.ones(2)).compile(compiler_options=options)(jnp.ones(2))[0] == 2


def test_jtroac_run_compiles_its_programs_with_the_compiler_options_it_is_given():
    import jax
    from bench import jtroac_run

    tiny = dict(num_envs=2, utd=1, batch=8, epoch_steps=4, warmup=2, epochs=2)
    with pytest.raises(jax.errors.JaxRuntimeError, match="xla_gpu_enable_command_buffer"):
        jtroac_run("pendulum", "sac", 1, "x", compiler_options={"xla_gpu_enable_command_buffer": "NOT_A_COMMAND"}, **tiny)


def test_the_xla_part_times_each_run_under_each_variant_against_the_first(tmp_path, monkeypatch):
    import json

    calls = []

    def fake_run(env_name, algos, seeds, label, compiler_options=None, **settings):
        calls.append((algos, seeds, compiler_options, settings["epoch_steps"]))
        faster = compiler_options != list(bench.XLA_VARIANTS.values())[0]
        return {"part": f"jtroac {algos} x{seeds} {label}", "env_steps_per_s": 150.0 if faster else 100.0}

    monkeypatch.setattr(bench, "jtroac_run", fake_run)
    bench.main(["--parts", "xla", "--env", "pendulum", "--paper-epoch-steps", "10", "--epoch-steps", "2816",
                "--out", str(tmp_path)])
    variants = list(bench.XLA_VARIANTS.values())
    runs = [("sac", 1, 10), ("sac,oac,troac", 5, 10), ("sac", 1, 2816)]  # paper regime, sweep, Brax's settings
    assert calls == [(algos, seeds, variant, steps) for algos, seeds, steps in runs for variant in variants]
    results = json.load(open(tmp_path / "bench.json"))
    others = [r for r in results if r["compiler_options"] != variants[0]]  # each set against its regime's first
    assert [r["ratios"] for r in others] == [{label: 1.5} for label in ("xla paper regime", "xla sweep, paper regime",
                                                                        "xla brax hopper settings")
                                             for _ in variants[1:]]
    assert all(r["compiler_options"] in variants for r in results)

    calls.clear()  # --xla-regimes: only those runs, in the order given
    bench.main(["--parts", "xla", "--env", "pendulum", "--paper-epoch-steps", "10", "--xla-regimes", "sweep,paper",
                "--out", str(tmp_path)])
    assert calls == [(algos, seeds, variant, 10) for algos, seeds in (("sac,oac,troac", 5), ("sac", 1))
                     for variant in variants]


def test_the_xla_part_is_set_against_brax_when_the_same_process_ran_it(tmp_path, monkeypatch):
    import json

    def fake_run(env_name, algos, seeds, label, compiler_options=None, **settings):
        loops = compiler_options == list(bench.XLA_VARIANTS.values())[1]
        return {"part": f"jtroac {algos} x{seeds} {label}", "env_steps_per_s": 1400.0 if loops else 1200.0}

    monkeypatch.setattr(bench, "jtroac_run", fake_run)
    monkeypatch.setattr(bench, "brax_sac", lambda *a, **k: {"part": "brax", "env_steps_per_s": 125.0})
    bench.main(["--parts", "paper,xla", "--xla-regimes", "sweep", "--algos", "sac", "--out", str(tmp_path)])
    results = json.load(open(tmp_path / "bench.json"))
    assert [r["ratios"] for r in results[2:4]] == [{"brax-1": 9.6}, {"xla sweep, paper regime": 1400 / 1200,
                                                                     "brax-1": 11.2}]
    bench.main(["--parts", "xla", "--xla-regimes", "sweep", "--out", str(tmp_path)])  # no Brax run: no ratio to it
    assert [r["ratios"] for r in json.load(open(tmp_path / "bench.json"))][:2] == [
        {}, {"xla sweep, paper regime": 1400 / 1200}]


@pytest.mark.parametrize("options, message", [
    (["--parts", "search,fast", "--env", "pendulum"], "--env pendulum: parts fast run Brax's trainer or MJX's solver"),
    (["--parts", "speed"], "--parts: unknown speed; choose from paper, sweep"),
    (["--env", "cartpole"], "argument --env: invalid choice: 'cartpole'"),
    (["--xla-regimes", "paper,fast"], "--xla-regimes: unknown fast; choose from paper, sweep, brax"),
    (["--profile-regimes", ","], "--profile-regimes: unknown ''; choose from paper, brax"),
    (["--parts", "paper,paper"], "--parts lists paper twice: give each once"),
    (["--twin-batches", "0,-1"], "--twin-batches: comma-separated whole numbers >= 1, got '0,-1'"),
    (["--paper-epoch-steps", "0"], "--paper-epoch-steps 0: --steps must be > 0, got 0"),
    (["--epoch-steps", "100"], "--epoch-steps 100: --steps must be at least --warmup (8192), got 300"),
    (["--sweep-envs", "0"], "--sweep-envs must be >= 1, got 0"),
    (["--algos", "sac,toac"], "--algos: unknown toac; choose from sac, oac, troac"),
    (["--impl-envs", "hopper,pendulum"], "--impl-envs: unknown pendulum; choose from hopper, halfcheetah, ant"),
    (["--learner-agents", "1,0"], "--learner-agents: comma-separated whole numbers >= 1, got '1,0'"),
])
def test_bad_options_are_named_before_anything_runs(options, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        bench.main([*options, "--out", str(tmp_path / "b")])
    assert stopped.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    with pytest.raises(SystemExit) as stopped:  # --check refuses them too: it validates before anything runs
        bench.main([*options, "--out", str(tmp_path / "b"), "--check"])
    assert stopped.value.code == 2 and message in capsys.readouterr().err
    assert bench.main(["--out", str(tmp_path / "b"), "--check"]) == 0 and not (tmp_path / "b").exists()


@pytest.mark.slow
def test_both_implementations_step_the_tasks_physics_as_c_mujoco_does():
    model, n_frames = bench.env_model("ant")
    assert (model.opt.iterations, model.opt.ls_iterations, n_frames) == (1, 4, 5)  # Brax's ant's own solver options
    rows = list(bench.impls("hopper", [2], steps=2, agreement_steps=4))
    assert [(r["impl"], r["batch"]) for r in rows] == [("jax", 2), ("warp", 2)]
    for row in rows:  # within the step-for-step test's tolerance of C MuJoCo, re-synced every step
        assert row["env_steps_per_s"] > 0 and row["worst_qpos_error"] < 1e-3 and row["worst_qvel_error"] < 1e-3, row


def test_the_impls_part_without_warp_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    from mujoco.mjx import warp as mjx_warp

    monkeypatch.setattr(mjx_warp, "WARP_INSTALLED", False)
    with pytest.raises(SystemExit) as stopped:
        bench.main(["--parts", "impls", "--out", str(tmp_path / "b")])
    assert stopped.value.code == 2
    assert 'needs warp-lang: pip install "jtroac[warp]"' in capsys.readouterr().err
    with pytest.raises(SystemExit) as stopped:  # jtroac's runs on warp alike
        bench.main(["--parts", "brax", "--physics-impl", "warp", "--out", str(tmp_path / "b"), "--check"])
    assert stopped.value.code == 2 and "--physics-impl warp needs warp-lang" in capsys.readouterr().err


def test_jtroacs_runs_take_the_implementation_named(tmp_path):
    assert bench.main(["--parts", "paper,brax", "--physics-impl", "warp", "--out", str(tmp_path / "b"), "--check"]) == 0
    settings = dict(bench.hopper_settings(), physics_impl="warp")
    config, _ = bench.jtroac_args("hopper", "sac", 1, epoch_steps=12800, **settings)
    assert config.physics_impl == "warp"


def test_the_benchmark_steps_warp_as_training_does_without_iteration_warnings():
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    model, _ = bench.env_model("ant")  # 1 solver iteration: every world would print at every step
    options = bench.impl_model(model, "warp").opt._impl
    assert options.warn_overflow & (OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS) == 0
    assert options.warn_overflow & OverflowType.NARROWPHASE  # lost contacts are still reported


@pytest.mark.slow
def test_warp_worlds_keep_their_contacts_at_a_batch_that_outgrows_one_worlds_buffer():
    model, n_frames = bench.env_model("hopper")
    # hopper lands within 60 steps; 32 worlds need more than one world's 48 contacts
    assert int(bench.impl_data(model, "warp", 32)._impl.naconmax) == 32 * 48
    for impl in bench.IMPLS:
        assert bench.batch_deviation(model, impl, n_frames, batch=32, steps=60) < 1e-4, impl


def test_learner_cost_times_the_vmapped_step_of_both_forms():
    for step in ("separate", "fused"):
        result = bench.learner_cost("pendulum", 2, 32, updates=5, step=step)
        assert result["part"] == f"learner alone, {step} step, 2 agent(s), batch 32"
        assert result["ms_per_update"] > 0 and result["first_call_s"] > 0
        assert result["gradient_steps_per_s"] == pytest.approx(2 * 1e3 / result["ms_per_update"])
