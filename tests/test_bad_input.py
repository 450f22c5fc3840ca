"""Every input a user can type gets one clear line: typed configs, impossible protocols, damaged checkpoints.

The four rows of the bad-input table run as a user runs them (``python train.py ...`` in a subprocess): one
``error:`` line on stderr, exit code 2, nothing written. The cross-field rules, the checkpoint cases and the
schemas are checked in-process.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from smoke_config import ROOT, make_cfg

from hyperrl.agents import AGENTS, AgentConfig
from hyperrl.agents.policy import CHECKPOINT_VERSION
from hyperrl.common.errors import ConfigError
from hyperrl.envs import SYSTEMS
from hyperrl.envs.factory import TRAINER_SET_ENV_ARGS
from hyperrl.report import main as report_main
from hyperrl.training.config_schema import ENV_SCHEMAS, AgentSchema, ProtocolSchema, one_line
from hyperrl.training.persistence import load_checkpoint, same_run
from hyperrl.training.protocol import Protocol
from hyperrl.training.train import train

CONF = ROOT / "conf"


def run_train(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", "HYDRA_FULL_ERROR": "0"},
        capture_output=True,
        text=True,
        timeout=300,
    )


def one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory) -> Path:
    """A smoke run folder with a checkpoint and no summary.json: what resume=true and resume=auto continue."""
    run_dir = tmp_path_factory.mktemp("interrupted") / "run"
    train(make_cfg("agent=td3"), run_dir)
    (run_dir / "summary.json").unlink()
    return run_dir


@pytest.fixture
def run_copy(interrupted_run, tmp_path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(interrupted_run, copy)
    return copy


# ---------------------------------------------------------------------------- the table, as a user types it
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["agent.actor_lr=abc"], ["agent.actor_lr", "abc", "float"]),
        (["seed=abc"], ["seed", "abc", "int"]),
        (["protocol=smoke", "protocol.batch_size=100000"], ["protocol.batch_size=100000", "no gradient update"]),
    ],
    ids=["actor_lr=abc", "seed=abc", "batch_size=100000"],
)
def test_table_row_fails_in_one_line_before_any_work(tmp_path, args, expected):
    run_dir = tmp_path / "run"
    result = run_train(*args, f"hydra.run.dir={run_dir}")
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    for word in expected:
        assert word in line
    assert not run_dir.exists()  # not even Hydra's .hydra/ folder


def test_table_row_truncated_checkpoint_fails_in_one_line_and_leaves_the_folder(run_copy):
    checkpoint = run_copy / "checkpoint.pt"
    checkpoint.write_bytes(checkpoint.read_bytes()[: checkpoint.stat().st_size // 2])
    before = snapshot(run_copy)
    result = run_train("protocol=smoke", "agent=td3", "device=cpu", "resume=true", f"hydra.run.dir={run_copy}")
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert str(checkpoint) in line and "truncated" in line and "remove the file" in line
    assert snapshot(run_copy) == before


def test_bad_value_in_a_sweep_fails_before_any_job(tmp_path):
    result = run_train(
        "protocol=smoke",
        "agent=td3",
        "seed=0,1",
        "protocol.batch_size=16,100000",
        f"hydra.sweep.dir={tmp_path / 's'}",
        "-m",
    )
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert "seed 0" in line and "protocol.batch_size=100000" in line  # names the job
    assert not (tmp_path / "s").exists()


# ---------------------------------------------------------------------------- types and keys, at composition
def compose_error(*overrides: str) -> str:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        with pytest.raises(Exception) as err:
            compose("config", overrides=list(overrides))
    return one_line(err.value)


@pytest.mark.parametrize(
    ("override", "line"),
    [
        ("agent.actor_lr=abc", "agent.actor_lr=abc: expected a number (float), got 'abc' (str)"),
        ("seed=abc", "seed=abc: expected an integer (int), got 'abc' (str)"),
        ("protocol.n_envs=2.5", "protocol.n_envs=2.5: expected an integer (int), got 2.5 (float)"),
        ("agent.use_params=maybe", "agent.use_params=maybe: expected true or false (bool), got 'maybe' (str)"),
        ("env.A_range=[0.1,x]", "env.A_range[1]=x: expected a number (float), got 'x' (str)"),
        ("protocol.max_steps=many", "protocol.max_steps=many: expected an integer (int) or null, got 'many' (str)"),
        ("device=[cpu]", "device=['cpu']: expected a string (str), got ['cpu'] (list)"),
    ],
)
def test_wrong_type_names_key_value_and_type(override, line):
    assert compose_error(override) == line


def test_unknown_key_is_named_with_the_known_ones():
    line = compose_error("agent.actor_learning_rate=1e-4")
    assert line.startswith("unknown key agent.actor_learning_rate; known keys of agent: ")
    assert "actor_lr" in line
    assert compose_error("env=ks", "env.A_range=[0.1,0.2]").startswith("unknown key env.A_range")  # a gyre key


def test_bad_override_syntax_is_one_line():
    assert compose_error("seed=[").startswith("cannot parse the override 'seed=['")


# ---------------------------------------------------------------------------- cross-field rules
SMOKE = {
    "name": "smoke",
    "total_episodes": 6,
    "warmup_episodes": 2,
    "eval_every": 4,
    "eval_episodes": 2,
    "n_envs": 2,
    "batch_size": 16,
    "updates_per_episode": 3,
    "buffer_size": 10000,
    "max_steps": 12,
}


def smoke(**changes) -> Protocol:
    return Protocol(**{**SMOKE, **changes})


def test_smoke_protocol_passes_every_rule():
    smoke().validate(episode_steps=12, policy_delay=2)
    assert smoke().planned_updates() == 3 * 2 * 2  # 2 training collections of 2 episodes, 3 updates each


def test_batch_larger_than_buffer():
    with pytest.raises(ConfigError, match="batch_size=20 exceeds protocol.buffer_size=10: the replay buffer can never"):
        smoke(batch_size=20, buffer_size=10).validate()


def test_first_update_needs_a_batch_with_the_episode_length_and_n_envs():
    # warm-up (1 collection) + first training collection = 2 x 2 envs x 12 steps = 48 transitions
    smoke(batch_size=48).validate(episode_steps=12)
    with pytest.raises(ConfigError, match=r"2 collections x n_envs=2 x 12 steps = 48\): the first training"):
        smoke(batch_size=49).validate(episode_steps=12)
    with pytest.raises(ConfigError, match="the whole run collects at most 72, so it would make no gradient update"):
        smoke(batch_size=1000).validate(episode_steps=12)


def test_max_steps_shortens_the_episodes_the_rule_counts(tmp_path):
    # The trainer passes the env's episode length under the protocol: max_steps=3 leaves 2 x 2 x 3 = 12 < 16.
    with pytest.raises(ConfigError, match=r"x 3 steps = 12\)"):
        train(make_cfg("agent=td3", "protocol.max_steps=3"), tmp_path / "run", check_only=True)
    assert not (tmp_path / "run").exists()


def test_warm_up_rounded_up_to_whole_collections_can_leave_no_training():
    # 3 warm-up episodes in collections of 4 are 4 episodes: all of total_episodes=4, no update would follow.
    with pytest.raises(
        ConfigError, match="collected as 1 collection.* of n_envs=4 episodes, 4 episodes, which reaches"
    ):
        smoke(warmup_episodes=3, n_envs=4, total_episodes=4).validate()
    smoke(warmup_episodes=3, n_envs=4, total_episodes=5).validate()


def test_no_updates_per_episode_means_no_learning():
    with pytest.raises(ConfigError, match="updates_per_episode must be >= 1, got 0: without gradient updates"):
        smoke(updates_per_episode=0).validate()


def test_policy_delay_beyond_every_update_never_trains_the_actor(tmp_path):
    with pytest.raises(ConfigError, match="agent.policy_delay=13 exceeds the 12 gradient updates"):
        train(make_cfg("agent=td3", "agent.policy_delay=13"), tmp_path / "run", check_only=True)
    train(make_cfg("agent=td3", "agent.policy_delay=12"), tmp_path / "run", check_only=True)
    assert not (tmp_path / "run").exists()  # check_only writes nothing


def test_protocol_types_are_checked_without_hydra():
    with pytest.raises(ConfigError, match=r"protocol.batch_size must be an integer, got '16' \(str\)"):
        smoke(batch_size="16").validate()
    with pytest.raises(ConfigError, match="protocol.max_steps must be an integer or null, got True"):
        smoke(max_steps=True).validate()


def test_eval_every_beyond_the_run_still_evaluates_at_the_end(tmp_path):
    summary = train(make_cfg("agent=td3", "protocol.eval_every=1000"), tmp_path)
    assert [e["episode"] for e in summary["evaluations"]] == [summary["episodes"]]
    assert summary["updates"] > 0


# ---------------------------------------------------------------------------- damaged checkpoints
def damage(checkpoint: Path, how: str) -> None:
    if how == "truncated":
        checkpoint.write_bytes(checkpoint.read_bytes()[:1000])
    elif how == "empty":
        checkpoint.write_bytes(b"")
    elif how == "garbage":
        checkpoint.write_bytes(b"not a torch file\n" * 50)
    elif how == "another version":
        data = torch.load(checkpoint, weights_only=True)
        torch.save({**data, "version": CHECKPOINT_VERSION + 1}, checkpoint)
    elif how == "not a checkpoint":
        torch.save({"weights": torch.zeros(3)}, checkpoint)


@pytest.mark.parametrize(
    ("how", "message"),
    [
        ("truncated", "is damaged or truncated"),
        ("empty", "is empty"),
        ("garbage", "is damaged or truncated"),
        ("another version", f"is in checkpoint format {CHECKPOINT_VERSION + 1}, this trainer reads format"),
        ("not a checkpoint", "is not a checkpoint written by hyperrl.training"),
    ],
)
@pytest.mark.parametrize("resume", ["true", "auto"])
def test_damaged_checkpoint_is_one_line_and_the_folder_is_untouched(run_copy, how, message, resume):
    checkpoint = run_copy / "checkpoint.pt"
    damage(checkpoint, how)
    before = snapshot(run_copy)
    with pytest.raises(ConfigError) as err:
        train(make_cfg("agent=td3", f"resume={resume}"), run_copy)
    assert str(err.value).startswith(f"{checkpoint} {message}")
    assert "\n" not in str(err.value)
    assert snapshot(run_copy) == before


def test_checkpoint_carries_its_format_version_and_an_unversioned_one_still_resumes(run_copy):
    checkpoint = run_copy / "checkpoint.pt"
    data = load_checkpoint(checkpoint)
    assert data["version"] == CHECKPOINT_VERSION
    del data["version"]  # as written before the format had a version: format 1
    torch.save(data, checkpoint)
    assert train(make_cfg("agent=td3", "resume=true"), run_copy, check_only=True) == {"checked": True, "resume": True}


# ---------------------------------------------------------------------------- the schemas are the contract
def test_schemas_follow_the_dataclasses_and_env_signatures():
    assert [f.name for f in dataclasses.fields(AgentSchema)] == ["name"] + [
        f.name for f in dataclasses.fields(AgentConfig)
    ]
    assert [f.name for f in dataclasses.fields(ProtocolSchema)] == [f.name for f in dataclasses.fields(Protocol)]
    for system, env_cls in SYSTEMS.items():
        keywords = [
            p.name
            for p in inspect.signature(env_cls.__init__).parameters.values()
            if p.kind is p.KEYWORD_ONLY and p.name not in TRAINER_SET_ENV_ARGS and p.name != "dtype"
        ]
        assert [f.name for f in dataclasses.fields(ENV_SCHEMAS[system])] == ["name", "system", *keywords]


def _without_schemas(conf: Path, out: Path) -> Path:
    """A copy of conf/ that does not extend the schemas: the composition the yaml files alone give."""
    shutil.copytree(conf, out)
    config = out / "config.yaml"
    config.write_text("".join(line for line in config.read_text().splitlines(True) if "train_schema" not in line))
    for env_yaml in (out / "env").glob("*.yaml"):
        lines = env_yaml.read_text().splitlines(True)
        if "defaults:\n" not in lines:  # system: gym names no schema; GymParamEnv checks its own keys
            continue
        start = lines.index("defaults:\n")
        env_yaml.write_text("".join(lines[:start] + lines[start + 3 :]))
    return out


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


def test_schemas_change_no_composed_value_of_any_yaml(tmp_path):
    plain_conf = _without_schemas(CONF, tmp_path / "conf")
    names = {group: sorted(p.stem for p in (CONF / group).glob("*.yaml")) for group in ("env", "agent", "protocol")}
    # Each env beside one agent, and each agent under each protocol: a section's schema reads its own yaml only,
    # so every env x agent pair would repeat these checks (and took two minutes).
    combos = [(env, "hyperl", "quick") for env in names["env"]]
    combos += [("ks_param", agent, protocol) for agent in names["agent"] for protocol in names["protocol"]]
    studies = [f"+study={p.stem}" for p in (CONF / "study").glob("*.yaml")]
    cases = [[f"env={e}", f"agent={a}", f"protocol={p}"] for e, a, p in combos] + [[s] for s in studies]
    composed = {}
    for conf in (CONF, plain_conf):
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            composed[conf] = [_plain(compose("config", overrides=case)) for case in cases]
    for case, typed, plain in zip(cases, composed[CONF], composed[plain_conf], strict=True):
        for section in ("env", "agent", "protocol"):
            assert {k: typed[section][k] for k in plain[section]} == plain[section], (case, section)
        assert {k: v for k, v in typed.items() if k not in ("env", "agent", "protocol")} == {
            k: v for k, v in plain.items() if k not in ("env", "agent", "protocol")
        }, case
        # The keys the schema adds take the values the library would use anyway: the agent is the same agent.
        name = plain["agent"]["name"]
        base = AGENTS[name]
        assert AgentConfig.from_mapping(base, typed["agent"]) == AgentConfig.from_mapping(base, plain["agent"]), case


def test_study_configs_keep_their_launcher_sweep_and_resume():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for study in sorted(p.stem for p in (CONF / "study").glob("*.yaml")):
            cfg = compose("config", overrides=[f"+study={study}"], return_hydra_config=True)
            assert cfg.hydra.launcher._target_.endswith("JoblibLauncher"), study
            assert {"seed", "env", "agent"} <= set(cfg.hydra.sweeper.params), study
            assert cfg.resume == "auto" and cfg.protocol.name == "quick"


def test_committed_runs_still_match_their_composed_config():
    results = ROOT / "docs" / "results"
    # The main studies' runs, and those of a study kept in a folder of its own (cpu-quick/bf16).
    patterns = ("*/runs/*/*/seed*/config.yaml", "*/bf16/runs/*/*/seed*/config.yaml")
    configs = sorted(path for pattern in patterns for path in results.glob(pattern))
    if not configs:
        pytest.skip("no committed run folders")
    composed: dict[tuple[str, ...], dict] = {}  # one composition per (env, agent, protocol, precision): seeds share it
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for path in configs:
            previous = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
            env, agent, protocol = (previous[k]["name"] for k in ("env", "agent", "protocol"))
            precision = previous.get("precision", "fp32")
            overrides = (f"env={env}", f"agent={agent}", f"protocol={protocol}", f"precision={precision}")
            if overrides not in composed:
                composed[overrides] = _plain(compose("config", overrides=list(overrides)))
            assert same_run(previous, {**composed[overrides], "seed": previous["seed"]}), path


# ---------------------------------------------------------------------------- python -m hyperrl.report
def write_run(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(
        "env: {name: gyre_param}\nagent: {name: td3}\nprotocol: {name: quick, warmup_episodes: 1}\nseed: 0\n"
    )
    (folder / "metrics.csv").write_text("episode,return,eval_return_mean\n1,-3,\n2,-2,-2\n")
    (folder / "summary.json").write_text(json.dumps({"evaluations": [{"episode": 2, "eval_return_mean": -2.0}]}))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{runs}", "--smooth", "abc"], "argument --smooth: expected an integer, got 'abc'"),
        (["{runs}", "--smooth", "0"], "argument --smooth: must be >= 1, got 0"),
        (["{runs}", "--reps", "0"], "argument --reps: must be >= 1, got 0"),
        (["{runs}", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
        (["{runs}", "--bogus"], "unrecognized arguments: --bogus"),
        (["{tmp}/nope"], "no such folder"),
        (["{tmp}/a_file"], "is not a folder"),
        (["{runs}", "--out", "{tmp}/a_file"], "is a file, not a folder"),
        (["{runs}", "--out", "{tmp}/a_file/out"], "is a file, not a folder"),
        (["{tmp}/broken"], "cannot read the run folders"),
        (["{tmp}/empty"], "no run folders"),
    ],
)
def test_report_bad_arguments_fail_in_one_line(tmp_path, capsys, args, message):
    write_run(tmp_path / "runs" / "r0")
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "empty").mkdir()
    write_run(tmp_path / "broken" / "r0")
    (tmp_path / "broken" / "r0" / "config.yaml").write_text("env: [unclosed\n")
    argv = [a.format(runs=tmp_path / "runs", tmp=tmp_path) for a in args]
    with pytest.raises(SystemExit) as err:
        report_main(argv + ([] if "--out" in argv else ["--out", str(tmp_path / "out")]))
    assert err.value.code == 2
    line = one_error_line(capsys.readouterr().err)
    assert message in line
    assert not (tmp_path / "out").exists()


def test_report_bad_argument_as_a_user_types_it(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "hyperrl.report", str(tmp_path), "--smooth", "abc"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "--smooth: expected an integer" in one_error_line(result.stderr)
