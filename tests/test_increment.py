"""GPU increments: the compact run state (size at the known preset's shapes, round trip, damage,
foreign configs), the compile-cache archive, phase lines, and a run that continues from its state
alone (a fresh device machine) through the CLI."""

from __future__ import annotations

import dataclasses
import json
import tarfile
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses

from mjnav.errors import ConfigError, MjnavError
from mjnav.learn import increment, runs
from mjnav.learn.config import make_config
from mjnav.learn.networks import observation_size_for
from mjnav.learn.ppo import TrainState, make_learner


def _state_of(cfg, num_envs: int) -> TrainState:
    """A TrainState of ``cfg``'s network without building any world (only the shapes matter)."""
    obs = observation_size_for(cfg.num_beams, 4)
    env = SimpleNamespace(observation_size=obs, action_size=2, num_envs=num_envs)
    _, nets, optimizer, _, _ = make_learner(cfg, env)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(0), 3)
    params = ppo_losses.PPONetworkParams(
        policy=nets.policy_network.init(k1), value=nets.value_network.init(k2)
    )
    # Non-zero moments, so the bfloat16 round trip is tested on real numbers.
    opt = jax.tree.map(
        lambda x: x + 1e-3 if jnp.issubdtype(x.dtype, jnp.floating) else x, optimizer.init(params)
    )
    return TrainState(
        params=params,
        optimizer_state=opt,
        normalizer_params=running_statistics.init_state(specs.Array((obs,), jnp.dtype("float32"))),
        env_steps=jnp.asarray(253_952, jnp.int32),
        rng=k3,
    )


def _run_folder(tmp_path: Path, cfg) -> Path:
    run = tmp_path / "run"
    spec = {"num_beams": cfg.num_beams}
    runs.write_run_header(run, cfg, spec)
    (run / "progress.jsonl").write_text(json.dumps({"update": 7, "agent_steps": 1}) + "\n")
    return run


@pytest.fixture(scope="module")
def known_state():
    cfg = make_config("known", out="")
    return cfg, _state_of(cfg, 3968)


def test_known_state_fits_what_a_device_call_returns(tmp_path, known_state):
    """At 1081 beams (the known preset), the state files plus a compile cache of the largest
    size that is kept stay inside 4 files, 15 MiB each, 48 MiB together."""
    cfg, state = known_state
    run = _run_folder(tmp_path, cfg)
    out = tmp_path / "state"
    meta = increment.save_compact_state(out, run, state, 7, increment.config_digest(cfg))
    sizes = increment.return_sizes(out)
    assert set(sizes) == {"state.msgpack", "opt.msgpack", "run.tar.gz"}
    assert meta["update"] == 7 and meta["agent_steps"] == 253_952
    # The cache archive is refused above file_bytes; the worst case that is kept still fits.
    (out / increment.cache_archive_name("nvidia-h100")).write_bytes(
        b"\0" * increment.RETURN_LIMITS["file_bytes"]
    )
    increment.check_return_sizes(out)
    weights = sizes["state.msgpack"] + sizes["opt.msgpack"]
    assert weights > 20e6  # the real network (two 5696 x 256 dense layers, and Adam's moments)


def test_compact_state_round_trip_and_damage(tmp_path, known_state):
    cfg, state = known_state
    run = _run_folder(tmp_path, cfg)
    out = tmp_path / "state"
    digest = increment.config_digest(cfg)
    increment.save_compact_state(out, run, state, 7, digest)
    fresh = _state_of(dataclasses.replace(cfg), 3968).replace(rng=jax.random.PRNGKey(9))
    back, update = increment.load_compact_state(out, fresh, digest)
    assert update == 7
    same = jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), state.params, back.params)
    assert all(jax.tree.leaves(same))  # float32 weights exactly
    assert np.array_equal(back.rng, state.rng) and int(back.env_steps) == 253_952
    for a, b in zip(
        jax.tree.leaves(state.optimizer_state), jax.tree.leaves(back.optimizer_state), strict=True
    ):
        assert a.dtype == b.dtype  # back to the run's dtypes: the update does not recompile
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-2, atol=1e-6)
    # Another configuration's state is named as such.
    other = increment.config_digest(dataclasses.replace(cfg, learning_rate=1e-4))
    with pytest.raises(MjnavError, match="another run configuration"):
        increment.load_compact_state(out, fresh, other)
    # A weight file cut off in transfer is refused by its digest, naming the file.
    data = (out / "opt.msgpack").read_bytes()
    (out / "opt.msgpack").write_bytes(data[: len(data) // 2])
    with pytest.raises(MjnavError, match="opt.msgpack: does not match its digest"):
        increment.read_compact_meta(out)


def test_state_of_another_network_is_named(tmp_path):
    small = make_config("smoke", out="")
    run = _run_folder(tmp_path, small)
    out = tmp_path / "state"
    digest = increment.config_digest(small)
    increment.save_compact_state(out, run, _state_of(small, 64), 3, digest)
    wider = _state_of(dataclasses.replace(small, num_beams=128), 64)
    with pytest.raises(MjnavError, match="weights do not fit this run's network"):
        increment.load_compact_state(out, wider, digest)


def test_state_format_is_checked(tmp_path):
    out = tmp_path / "state"
    out.mkdir()
    with tarfile.open(out / "run.tar.gz", "w:gz") as tar:
        f = tmp_path / "state.json"
        f.write_text(json.dumps({"format": 99, "sha256": {}}))
        tar.add(f, arcname="state.json")
    with pytest.raises(MjnavError, match="state format 99"):
        increment.read_compact_meta(out)
    (out / "run.tar.gz").write_bytes(b"not a tar")
    with pytest.raises(MjnavError, match="not a readable run state"):
        increment.read_compact_meta(out)


def test_compile_cache_archive(tmp_path):
    cache = tmp_path / "xla"
    (cache / "sub").mkdir(parents=True)
    (cache / "jit_update-abc-cache").write_bytes(b"x" * 1000)
    (cache / "sub" / "autotune").write_bytes(b"y" * 10)
    arc = increment.pack_compile_cache(cache, tmp_path / "xla-cpu.tar.xz")
    assert increment.unpack_compile_cache(arc, tmp_path / "back") == 2
    assert (tmp_path / "back" / "sub" / "autotune").read_bytes() == b"y" * 10
    with pytest.raises(MjnavError, match="over the 0 MiB"):
        increment.pack_compile_cache(cache, tmp_path / "big.tar.xz", limit=10)
    assert not (tmp_path / "big.tar.xz").exists()
    (tmp_path / "bad.tar.xz").write_bytes(b"garbage")
    with pytest.raises(MjnavError, match="not a readable compile cache"):
        increment.unpack_compile_cache(tmp_path / "bad.tar.xz", tmp_path / "x")
    assert increment.card_name() == "cpu"


def test_phase_clock_lines():
    lines: list[str] = []
    clock = increment.PhaseClock(lines.append)
    clock.mark("worlds built", "2 worlds")
    assert lines[0].startswith("[") and "worlds built (2 worlds):" in lines[0]
    assert "worlds built" in clock.phases and clock.elapsed() >= 0


# The small A2C run of test_learn_runs and test_ppo (one compiled update for the three). No
# warm-up on resume (warmup_steps=0: its program alone took 36 s to compile in the suite, and
# tests/test_world_mix.py tests it); what is checked here is what the state carries.
TINY = ["--worlds", "tube:2:4", "--set", "unroll_length=8", "--set", "warmup_steps=0"]


# What increment.enable_compile_cache sets (the CLI's --compile-cache): the suite's values come
# back after a test that calls it, so the worker's later keys are those of the other worker.
_CACHE_SETTINGS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
    "jax_persistent_cache_enable_xla_caches",
)


@pytest.fixture
def restore_compile_cache():
    """The CLI's --compile-cache changes the process's cache settings: put the suite's back."""
    before = {name: getattr(jax.config, name) for name in _CACHE_SETTINGS}
    yield
    for name, value in before.items():
        jax.config.update(name, value)
    increment._reset_cache()  # noqa: SLF001


def test_a_compile_cache_serves_from_the_folder_it_is_unpacked_to(tmp_path, restore_compile_cache):
    """The increment's round trip: a cache packed on one machine and unpacked at another path
    serves its programs. JAX writes the folder's path into every key while its XLA side caches
    are on, and then a moved cache missed every program."""
    import jax.numpy as jnp
    from jax import monitoring

    hits: list[str] = []

    def listen(event: str, duration: float, **kw) -> None:
        if event == "/jax/compilation_cache/cache_retrieval_time_sec":
            hits.append(event)

    x = jnp.arange(8.0)
    monitoring.register_event_duration_secs_listener(listen)
    try:
        increment.enable_compile_cache(tmp_path / "there")
        jax.jit(lambda v: jnp.sin(v) * 3.0 + 0.5)(x).block_until_ready()
        assert increment.count_cache_entries(tmp_path / "there") >= 1 and not hits
        arc = increment.pack_compile_cache(tmp_path / "there", tmp_path / "xla-cpu.tar.xz")
        assert increment.unpack_compile_cache(arc, tmp_path / "here") >= 1
        increment.enable_compile_cache(tmp_path / "here")
        # Another function object of the same program: traced and lowered again, then looked up.
        jax.jit(lambda v: jnp.sin(v) * 3.0 + 0.5)(x).block_until_ready()
    finally:
        monitoring.unregister_event_duration_listener(listen)
    assert hits, "the unpacked cache served nothing"


@pytest.mark.slow
def test_run_continues_from_its_state_alone(tmp_path, capsys, restore_compile_cache):
    """An increment on a fresh machine: the run folder is gone, only the state (and the compile
    cache) came back; the run continues from it with its curve and settings, prints its phases,
    and a resume from nothing, or to a smaller budget, is refused before any work."""
    from mjnav.cli import main

    run, state, cache = tmp_path / "run", tmp_path / "state", tmp_path / "xla"
    common = ["train", *TINY, "--out", str(run), "--state", str(state), "--no-eval"]
    extra = ["--checkpoint-every", "1", "--compile-cache", str(cache)]
    assert main([*common, *extra, "--timesteps", "128", "--algo", "a2c"]) == 0
    out = capsys.readouterr().out
    for phase in ("imports", "worlds built", "worlds reset", "first update (compile + run)"):
        assert f"] {phase}" in out
    assert "compile cache packed" in out
    assert {"state.msgpack", "opt.msgpack", "run.tar.gz", "xla-cpu.tar.xz"} <= {
        p.name for p in state.iterdir()
    }
    increment.check_return_sizes(state)
    import shutil

    shutil.rmtree(run)  # a fresh machine: only the state travelled
    assert main([*common, "--timesteps", "192"]) == 0
    out = capsys.readouterr().out
    assert "compact state of update 2" in out and "resumed from update 2" in out
    assert [r["update"] for r in runs.read_curve(run / "progress.jsonl")] == [1, 2, 3]
    assert json.loads((run / "config.json").read_text())["algo"] == "a2c"
    # The exported run folder reads like a finished run.
    made = increment.state_to_run(state, tmp_path / "policy")
    _, spec, params = runs.load_run(made)
    assert len(params) == 3 and spec["num_beams"] == 64
    # A smaller budget than trained: refused at once.
    assert main(["train", "--out", str(run), "--resume", "--timesteps", "64"]) == 2
    assert "already trained 192" in capsys.readouterr().err
    # Nothing to resume from: refused, nothing trained from fresh weights.
    shutil.rmtree(run / "checkpoints")
    shutil.rmtree(run / "best", ignore_errors=True)
    assert main(["train", "--out", str(run), "--resume", "--timesteps", "256"]) == 2
    assert "holds no checkpoint, best checkpoint or compact state" in capsys.readouterr().err


def test_unwritable_out_is_refused_first(tmp_path, capsys):
    from mjnav.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["train", "--out", str(blocker / "run")]) == 2
    captured = capsys.readouterr()
    assert "is a file" in captured.err and "training" not in captured.out


def test_config_error_on_bad_compile_cache(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ConfigError, match="compile_cache"):
        increment.enable_compile_cache(blocker / "cache")


def test_the_adaptive_learning_rate_travels_exactly_in_the_compact_state():
    """Adam's moments go in bfloat16, a scalar such as desired_kl's learning rate in its own
    dtype: a rate rounded at every increment would drift."""
    import optax
    from flax import serialization

    from mjnav.learn.ppo import TrainState

    opt = optax.inject_hyperparams(optax.adam)(learning_rate=3e-4)
    params = {"w": jnp.linspace(0.1, 1.0, 5)}
    st = opt.init(params)
    st = st._replace(hyperparams={**st.hyperparams, "learning_rate": jnp.float32(2.3456789e-5)})
    state = TrainState(params=params, optimizer_state=st, normalizer_params={},
                       env_steps=jnp.int32(0), rng=jax.random.PRNGKey(0))  # fmt: skip
    _, opt_bytes = increment.compact_bytes(state)
    back = serialization.from_bytes(st, opt_bytes)
    assert np.asarray(back.hyperparams["learning_rate"]).dtype == np.float32
    assert float(back.hyperparams["learning_rate"]) == float(jnp.float32(2.3456789e-5))
    # Adam's b2 is a hyperparameter there too: 0.999 in bfloat16 is 1.0, and Adam's bias
    # correction would divide by zero after a resume.
    assert float(back.hyperparams["b2"]) == float(jnp.float32(0.999))
    assert np.asarray(jax.tree.leaves(back.inner_state)[1]).dtype == jnp.bfloat16  # a moment
