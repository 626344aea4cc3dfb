"""Errors in the user's words (issue 31 §2): a config error names the option typed and what it
accepts, with the nearest name where one is close; an unknown option prints the command's own
usage and the command it belongs to; DDQN --resume says what to do instead; old spellings gone."""

from __future__ import annotations

import pytest

from mjnav.cli.main import main


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """The error output of ``mjnav argv``, which must exit 2 without a traceback."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's refusals
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--set", "learning_rat=1e-4"], "--set: unknown or fixed field 'learning_rat'"),
        (["--set", "learning_rat=1e-4"], "did you mean 'learning_rate'?"),
        (["--preset", "smok"], "--preset: unknown preset 'smok' (one of smoke"),
        (["--preset", "smok"], "did you mean 'smoke'?"),
        (["--algo", "sac"], "--algo: unknown algorithm 'sac' (one of ppo, a2c, ddqn)"),
        (["--compute-dtype", "float16"], "--compute-dtype: unknown dtype 'float16'"),
        (["--seed", "-1"], "--seed: expected a seed, an integer from 0 to 4294967295"),
        (["--worlds", "tube:0:4"], "--worlds: tube:0:4: AGENTS must be an integer >= 1"),
    ],
)
def test_train_errors_name_the_option_typed(capsys, tmp_path, argv, says):
    err = _err(capsys, ["train", "--preset", "smoke", *argv, "--out", str(tmp_path / "r")])
    assert says in err and "config " not in err, err


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--dynamics", "wheel"], "--dynamics: unknown dynamics 'wheel' (one of planar, wheeled)"),
        (["--dynamics", "wheel"], "did you mean 'wheeled'?"),
        (["--engine", "C"], "--engine: unknown engine 'C' (one of mjx, c; lower case)"),
    ],
)
def test_eval_errors_name_the_option_typed(capsys, argv, says):
    err = _err(capsys, ["eval", "--policy", "scripted", "--world", "tube", *argv])
    assert says in err and "config " not in err and "physics.engine" not in err, err


@pytest.mark.parametrize(
    "argv, says",
    [
        (
            ["transfer", "--policy", "R", "--json", "x.json"],
            "--json is an option of mjnav bench, bench-train, eval",
        ),
        (
            ["train", "--num-worlds", "4"],
            "(did you mean --worlds? --num-worlds is an option of mjnav bench, demo, eval,",
        ),
        (["eval", "--policy", "scripted", "--epsiodes", "3"], "did you mean --episodes?"),
    ],
)
def test_an_unknown_option_prints_the_commands_own_usage(capsys, argv, says):
    err = _err(capsys, argv)
    assert err.startswith(f"usage: mjnav {argv[0]} "), err
    assert f"mjnav {argv[0]}: error: unrecognized arguments" in err and says in err, err


def test_plot_without_arguments_names_its_choices(capsys):
    err = _err(capsys, ["plot"])
    assert "{algos,worlds}" in err.splitlines()[-1] and "kind" not in err, err


def test_ddqn_resume_says_what_to_do_instead(capsys, tmp_path):
    from mjnav.learn.config import TrainConfig

    run = tmp_path / "d"
    run.mkdir()
    (run / "config.json").write_text(TrainConfig(algo="ddqn", out=str(run)).to_json())
    err = _err(capsys, ["train", "--out", str(run), "--resume"])
    assert f"--resume {run}: a DDQN run cannot be continued" in err
    assert "--algo ddqn --out OTHER_FOLDER" in err and "config resume" not in err


def test_memory_message_uses_the_current_option_name():
    from mjnav.eval.bench import check_memory
    from mjnav.sim.env import make_env

    env = make_env("tube", 2, lidar__num_beams=64)
    with pytest.raises(Exception) as e:
        check_memory(env, 30000, free=10**6, device="test")
    assert "use --num-worlds " in str(e.value) and "--worlds " not in str(e.value)
    assert "," not in str(e.value).split("use --num-worlds ")[1]  # a number one can type


def test_replay_page_note_uses_the_current_option_name():
    from mjnav.eval.replay import page_size_note

    note = page_size_note(64, 16, 5000, 1081)
    assert (
        note is not None
        and "a smaller --num-worlds or --no-rays" in note
        and " --worlds" not in note
    )


def test_init_from_another_beam_count_says_how_to_match(capsys, tmp_path):
    from mjnav.paths import DEFAULT_POLICY

    argv = ["train", "--preset", "smoke", "--init-from", str(DEFAULT_POLICY)]
    err = _err(capsys, [*argv, "--out", str(tmp_path / "r")])
    assert "its policy reads 1081 lidar beams, this run 64 (--preset smoke)" in err
    assert "pass --set num_beams=1081 to match it, or a preset with 1081 beams (compare," in err
    assert "there," not in err and not (tmp_path / "r" / "config.json").exists()
