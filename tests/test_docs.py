"""The documentation site builds with warnings as errors, so a docstring that breaks the API reference fails here;
and every code block of the pages that claims to run runs, on every shipped env it applies to."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def test_docs_build_without_warnings(tmp_path):
    for module in ("sphinx", "furo", "myst_parser"):
        pytest.importorskip(module, reason=f"{module} is not installed: pip install -e '.[docs]' builds the docs")
    out = tmp_path / "html"
    # Exactly the documented command (docs/index.md), into a fresh folder so nothing is cached.
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", str(ROOT / "docs"), str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f"sphinx-build failed:\n{result.stderr[-4000:]}"
    for page in ("index", "getting-started", "architecture", "systems", "training", "evaluation", "results"):
        assert (out / f"{page}.html").is_file(), f"{page}.html was not built"
    api = (out / "api.html").read_text()
    # autodoc really imported the package: a public class of each layer has its entry in the reference.
    for name in (
        "hyperrl.envs.KSEnv",
        "hyperrl.nets.HyperActor",
        "hyperrl.report.load_runs",
        "hyperrl.evaluation.evaluate",
        "hyperrl.common.errors.ConfigError",
        "hyperrl.agents.base.build_agent",
        "hyperrl.training.train.train",
    ):
        assert f'id="{name}"' in api, f"{name} is missing from the API reference"


# ---------------------------------------------------------------------------- the pages' code blocks run
DOCS = ROOT / "docs"
PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
CONSOLE_BLOCK = re.compile(r"^```console\n(.*?)^```", re.S | re.M)
EXAMPLE = ROOT / "examples" / "reaction_diffusion"
# A committed finished run of each shipped env, for the blocks that load "a run" (a TD3 one: a hypernetwork actor
# costs 65 ms a step at batch 8 on one core, a plain MLP well under 1).
SHIPPED_RUNS = {
    "gyre_param": "docs/results/cpu-quick/runs/gyre_param/td3/seed0",
    "ks_param": "docs/results/cpu-quick/runs/ks_param/td3/seed0",
    "pendulum_param": "docs/results/cpu-quick/gym/runs/pendulum_param/td3/seed0",
    "cheetah_param": "docs/results/cpu-quick/gym/runs/cheetah_param/td3/seed0",
    "reaction_diffusion": "docs/results/cpu-quick/reaction-diffusion/runs/reaction_diffusion/td3/seed0",
}
# How each Python block of the pages runs, keyed by a line it holds: "run" as it stands; "policy" on the committed
# run of every shipped env (the block loads one run by a path, or by a placeholder such as runs/rd/hyperl);
# "replay" after the "policy" block, on the systems whose env has a `state` (KS, the gyre, the example);
# "class" defines a system, checked and rolled out; "sketch" only compiles (its `...` stands for the user's code,
# and the module it shows is tests/gym_toy_cart.py, which tests/test_gym_param.py runs).
BLOCKS = {
    ("estimation.md", "NoisyParams(0.1)"): "run",
    ("systems.md", "td = env.rollout(1000)"): "run",
    ("evaluation.md", "policy = hyperrl.load_policy("): "policy",
    ("evaluation.md", "start = first.select"): "replay",
    ("own-system.md", "class MyEnv(ParametricEnv):"): "class",
    ("own-system.md", "check_env_specs(env)"): "run",
    ("own-system.md", 'policy = hyperrl.load_policy("runs/rd/hyperl")'): "policy",
    ("own-system.md", "class Cart(gym.Env):"): "sketch",
}
# Shorter episodes and smaller batches (of more than 4) for the default suite; the slow tests run the blocks as they
# stand.
SHORTER = (
    (
        re.compile(r"batch_size=\[?(\d+)\]?"),
        lambda m: m.group(0).replace(m.group(1), "2") if int(m.group(1)) > 4 else m.group(0),
    ),
    (re.compile(r"expand\(256, 2\)\}, \[256\]"), lambda m: "expand(2, 2)}, [2]"),
    (re.compile(r"rollout\(1000\)"), lambda m: "rollout(5)"),
    (re.compile(r'make_env\(policy\.record\["env"\],'), lambda m: 'make_env({**policy.record["env"], "max_steps": 5},'),
)


def python_blocks() -> dict[tuple[str, str], str]:
    """Every Python block of ``docs/*.md`` by its key of :data:`BLOCKS` (one key, or the test of it fails)."""
    found = {}
    for page in sorted(DOCS.glob("*.md")):
        for code in PYTHON_BLOCK.findall(page.read_text()):
            keys = [key for key in BLOCKS if key[0] == page.name and key[1] in code]
            assert len(keys) == 1, f"{page.name}: a Python block matched {keys or 'no entry'} of BLOCKS:\n{code}"
            found[keys[0]] = code
    return found


def shorter(code: str) -> str:
    for pattern, replace in SHORTER:
        code = pattern.sub(replace, code)
    return code


def test_every_python_block_of_the_pages_is_run_here():
    assert sorted(python_blocks()) == sorted(BLOCKS)


def _run(code: str, namespace: dict, where: str) -> dict:
    exec(compile(code, where, "exec"), namespace)  # noqa: S102  (the docs' own code, run as a reader runs it)
    for line in code.splitlines():  # "expression   # torch.Size([...])": the value the comment promises
        expression, _, promised = line.partition("#")
        if promised.strip().startswith("torch.Size(") and expression.strip():
            assert str(eval(expression, namespace)) == promised.strip(), line  # noqa: S307
    return namespace


def _with_run(code: str, run: str) -> str:
    return re.sub(r'load_policy\("[^"]+"\)', f'load_policy("{ROOT / run}")', code)


def _needs(env: str, monkeypatch) -> None:
    if env == "cheetah_param":
        pytest.importorskip("mujoco", reason="cheetah_param needs MuJoCo: pip install -e '.[mujoco]'")
    if env == "reaction_diffusion":
        monkeypatch.syspath_prepend(str(EXAMPLE))


@pytest.mark.parametrize("key", [key for key, mode in BLOCKS.items() if mode == "run"], ids=" ".join)
def test_a_block_runs(key, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))  # the example's block imports its module, as its page says
    monkeypatch.chdir(ROOT)
    _run(shorter(python_blocks()[key]), {}, key[0])


@pytest.mark.parametrize("env", list(SHIPPED_RUNS))
@pytest.mark.parametrize("page", ["evaluation.md", "own-system.md"])
def test_a_policy_block_runs_on_every_shipped_env(page, env, monkeypatch):
    _needs(env, monkeypatch)
    blocks = python_blocks()
    (key,) = [k for k, mode in BLOCKS.items() if k[0] == page and mode == "policy"]
    namespace = _run(shorter(_with_run(blocks[key], SHIPPED_RUNS[env])), {}, page)
    env_obj = namespace["env"]
    if page == "own-system.md":
        assert namespace["returns"].shape == (*env_obj.batch_size, 1)
    replay = [k for k, mode in BLOCKS.items() if k[0] == page and mode == "replay"]
    if replay and hasattr(type(env_obj), "state"):
        _run(shorter(blocks[replay[0]]), namespace, page)  # it asserts the same rewards itself


def test_the_evaluation_page_block_runs_on_its_own_run():
    namespace = _run(shorter(python_blocks()[("evaluation.md", "policy = hyperrl.load_policy(")]), {}, "evaluation")
    assert namespace["td"]["next", "reward"].ndim == 3


@pytest.mark.parametrize("env", ["pendulum_param", "cheetah_param"])
def test_a_gym_envs_reset_output_replays_its_episode(env, monkeypatch):
    """What docs/own-system.md (section 6) and docs/evaluation.md say of a ``system: gym`` env's ``state``."""
    import hyperrl
    from hyperrl.envs import make_env

    _needs(env, monkeypatch)
    policy = hyperrl.load_policy(ROOT / SHIPPED_RUNS[env])
    env = make_env({**policy.record["env"], "max_steps": 6}, batch_size=3, seed=0)
    first = env.reset()
    td = env.rollout(6, policy, tensordict=first, auto_reset=False)
    again = env.rollout(6, policy, tensordict=env.reset(first.select("params", "state")), auto_reset=False)
    assert torch.equal(again["next", "reward"], td["next", "reward"])
    assert torch.equal(td["next", "state"], first["state"][:, None].expand(3, 6, 1))  # every step carries it


def test_the_class_of_the_contract_is_a_system(monkeypatch):
    from torchrl.envs.utils import check_env_specs

    namespace = _run(python_blocks()[("own-system.md", "class MyEnv(ParametricEnv):")], {}, "own-system")
    env = namespace["MyEnv"](batch_size=[4], seed=0)
    check_env_specs(env)
    assert env.rollout(10)["next", "reward"].shape == (4, 10, 1)


def test_a_sketch_compiles():
    for key, mode in BLOCKS.items():
        if mode == "sketch":
            compile(python_blocks()[key], key[0], "exec")


@pytest.mark.slow
@pytest.mark.parametrize("env", list(SHIPPED_RUNS))
def test_the_policy_blocks_run_as_they_stand(env, monkeypatch):
    """Whole episodes at the pages' batch sizes (minutes for KS and HalfCheetah)."""
    _needs(env, monkeypatch)
    blocks = python_blocks()
    for key in [k for k, mode in BLOCKS.items() if mode == "policy"]:
        _run(_with_run(blocks[key], SHIPPED_RUNS[env]), {}, key[0])


@pytest.mark.slow
def test_the_run_blocks_run_as_they_stand(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.chdir(ROOT)
    for key in [k for k, mode in BLOCKS.items() if mode == "run"]:
        _run(python_blocks()[key], {}, key[0])


@pytest.mark.slow
def test_the_refusals_the_own_system_page_shows_are_the_commands(tmp_path):
    """Each ``$ python train.py ...`` line of docs/own-system.md, run: its one ``error:`` line, as shown."""
    import os
    import shlex

    environment = {**os.environ, "PYTHONPATH": str(EXAMPLE)}
    pairs = []
    for block in CONSOLE_BLOCK.findall((DOCS / "own-system.md").read_text()):
        lines = block.strip().splitlines()
        pairs += [(lines[i][2:], lines[i + 1]) for i in range(0, len(lines), 2)]
    assert len(pairs) >= 10
    for k, (command, shown) in enumerate(pairs):
        argv = [*shlex.split(command), f"hydra.run.dir={tmp_path / str(k)}", "protocol=smoke"]  # never a long run
        done = subprocess.run([sys.executable, *argv[1:]], capture_output=True, text=True, cwd=ROOT,
                              env=environment, timeout=300)  # fmt: skip
        errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
        assert done.returncode == 2 and errors == [shown], f"{command}\n{done.stderr[-2000:]}"
        assert not (tmp_path / str(k)).exists()
