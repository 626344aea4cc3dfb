"""The card's preparation script (train/device/prepare.sh), run here on a clone of the repository:
what a device call carries is built from HEAD, the chosen starting point is the only init, and a
folder that is not a run is refused in one line."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture()
def clone(tmp_path: Path) -> Path:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs git and the repository's history")
    # The clone holds HEAD, not the working tree: commit a change of the script to test it.
    dest = tmp_path / "repo"
    subprocess.run(["git", "clone", "-q", "--shared", str(REPO), str(dest)], check=True)
    (dest / ".gpu").mkdir()
    (dest / ".gpu" / "site.tar.xz").write_bytes(b"site")  # make_site.sh downloads; not here
    return dest


def test_prepare_builds_the_carry_from_head_and_refuses_a_folder_that_is_not_a_run(clone, tmp_path):
    init = tmp_path / "policy-a"
    init.mkdir()
    (init / "params.msgpack").write_bytes(b"weights")
    (init / "network.json").write_text("{}")
    stale = clone / ".gpu" / "init" / "older"
    stale.mkdir(parents=True)
    script = ["bash", "train/device/prepare.sh"]
    p = subprocess.run([*script, str(init)], cwd=clone, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=clone, capture_output=True, text=True
    ).stdout.strip()
    assert f".gpu/src at {head}" in p.stdout
    assert (clone / ".gpu/src/mjnav/__init__.py").is_file()
    assert not (clone / ".gpu/src/tests").exists()  # mjnav/ only
    assert sorted(x.name for x in (clone / ".gpu/init").iterdir()) == ["policy-a"]
    assert "--init-from .gpu/init/policy-a" in p.stdout and '".gpu/state"' not in p.stdout
    # Again from the copy in .gpu/init, named relative to where the caller stands.
    again = subprocess.run(
        ["bash", str(clone / "train/device/prepare.sh"), "policy-a"],
        cwd=clone / ".gpu" / "init",
        capture_output=True,
        text=True,
    )
    assert again.returncode == 0, again.stderr
    assert (clone / ".gpu/init/policy-a/params.msgpack").read_bytes() == b"weights"
    # With a state that collect.sh kept, the call continues it: the state is carried in place of
    # the init (the two together overran the 64 MiB a call carries), and no --init-from is given.
    (clone / ".gpu/state").mkdir()
    (clone / ".gpu/state/run.tar.gz").write_bytes(b"state")
    cont = subprocess.run([*script, str(init)], cwd=clone, capture_output=True, text=True)
    assert cont.returncode == 0, cont.stderr
    call = cont.stdout[cont.stdout.index("device call:") :]
    assert '".gpu/state"' in call and '".gpu/init"' not in call and "--init-from" not in call

    bad = subprocess.run([*script, str(tmp_path / "missing")], cwd=clone, capture_output=True,
                         text=True)  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.strip() == f"prepare: {tmp_path / 'missing'}: not a run folder with " \
                                 "params.msgpack and network.json"  # fmt: skip
