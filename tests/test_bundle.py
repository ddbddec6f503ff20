"""Policy bundles without pickle: the numpy actor against SB3's own predict, the SB3 rebuild,
malicious files that must not run, and directories swapped whole across kills."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC, TD3

from agents.atomic_dir import MARKER, SWAPPING, complete_dir, settle, siblings, swap_in, write_dir
from agents.bundle import load_bundle, load_sb3_policy, save_bundle
from agents.policy import PolicyController, inference_microseconds
from agents.project_config import load_config
from configs.schema import ConfigError
from envs.ankle_env import SemiActiveAnkleEnv
from tests.conftest import ROOT

ALGORITHMS = {"ppo": PPO, "sac": SAC, "td3": TD3}
MARKER_FILE = "pwned"
# numpy and torch both compute in float32 but sum a layer's products in different orders (the
# BLAS build decides), and the scrambled weights below give pre-activations of tens: the two
# agree to about 1e-7 of those, a few 1e-6 at the output (3.6e-6 seen with numpy 2.4).
FLOAT32_AGREEMENT = 1e-5


@pytest.fixture(scope="module")
def cfg():
    return load_config(ROOT / "configs" / "paper.yaml")


def model_with_random_weights(algorithm: str, use_sde: bool = False, **policy_kwargs: object):
    """A small untrained model whose weights are scrambled so that every layer and the
    squashing matter (an untrained actor sits near zero)."""
    torch.manual_seed(1)
    kwargs = {"net_arch": [32, 16], **policy_kwargs}
    extra = {"use_sde": True} if use_sde else {}
    model = ALGORITHMS[algorithm](
        "MlpPolicy", SemiActiveAnkleEnv(), device="cpu", seed=0, policy_kwargs=kwargs, **extra
    )
    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(torch.randn_like(p) * 0.8)
    return model


def observations(n: int = 400) -> np.ndarray:
    return np.random.default_rng(0).normal(0.0, 2.0, (n, 6)).astype(np.float32)


@pytest.mark.parametrize("algorithm", ["ppo", "sac", "td3"])
def test_numpy_actor_of_a_bundle_equals_sb3_predict(tmp_path: Path, cfg, algorithm: str):
    model = model_with_random_weights(algorithm)
    bundle = load_bundle(save_bundle(model, None, cfg, algorithm, tmp_path / "b"))
    obs = observations()
    expected, _ = model.predict(obs, deterministic=True)
    got = bundle.actor(obs)
    assert np.abs(expected).max() > 0.5 and np.ptp(expected) > 0.5  # not a constant output
    np.testing.assert_allclose(got, expected, atol=FLOAT32_AGREEMENT, rtol=0)
    rebuilt = load_sb3_policy(tmp_path / "b")
    np.testing.assert_array_equal(rebuilt.predict(obs, deterministic=True)[0], expected)


def test_other_activations_layouts_and_gsde_match(tmp_path: Path, cfg):
    for i, (algorithm, kwargs) in enumerate(
        (
            ("ppo", {"activation_fn": torch.nn.ReLU, "net_arch": {"pi": [8, 8, 8], "vf": [4]}}),
            ("sac", {"activation_fn": torch.nn.ELU}),
            ("td3", {"activation_fn": torch.nn.LeakyReLU, "net_arch": [5]}),
            ("ppo", {"use_sde": True}),
            ("sac", {"use_sde": True}),  # the mean passes SAC's Hardtanh clip, then tanh
        )
    ):
        model = model_with_random_weights(algorithm, **kwargs)
        bundle = load_bundle(save_bundle(model, None, cfg, algorithm, tmp_path / f"{algorithm}{i}"))
        obs = observations(100)
        expected = model.predict(obs, deterministic=True)[0]
        np.testing.assert_allclose(bundle.actor(obs), expected, atol=FLOAT32_AGREEMENT)


def test_a_bundle_records_its_architecture_as_plain_json(tmp_path: Path, cfg):
    model = model_with_random_weights("ppo")
    info = json.loads((save_bundle(model, None, cfg, "ppo", tmp_path / "b") / "bundle.json").read_text())
    arch = info["architecture"]
    assert arch["policy_class"] == "ActorCriticPolicy" and arch["constructor"]["net_arch"] == [32, 16]
    assert arch["constructor"]["activation_fn"] == "Tanh"
    assert arch["actor_ops"][0] == ["linear", "mlp_extractor.policy_net.0"] and arch["squash"] is False
    assert info["observation"]["config"] == cfg.env.observation.model_dump(mode="json")
    assert info["action"]["config"] == cfg.env.action.model_dump(mode="json")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [
        MARKER,
        "bundle.json",
        "config.yaml",
        "normalisation.json",
        "weights.npz",
    ]


class Payload:
    """Unpickling this writes a file: the proof that a loader ran code from a bundle."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (Path.write_text, (self.target, "code ran"))


def test_a_bundle_records_the_observation_terms_history_and_residual_action(tmp_path: Path, cfg):
    other = load_config(
        ROOT / "configs" / "paper.yaml",
        ["env.observation.history_length=3", "env.action.mode=residual", "env.action.residual_range_deg=20"],
    )
    model = model_with_random_weights("ppo")  # observes the default 6 entries
    with pytest.raises(ConfigError, match=r"shape \(6,\) but env.observation gives 18 entries"):
        save_bundle(model, None, other, "ppo", tmp_path / "wrong")
    assert not (tmp_path / "wrong").exists() and not (tmp_path / "wrong.tmp").exists()
    from envs.ankle_env import SemiActiveAnkleEnv as Env

    env = Env(
        other,
        other.env,
        feedforward=other.controllers.feedforward,
        phase=other.controllers.phase_estimate,
    )
    model = PPO("MlpPolicy", env, device="cpu", policy_kwargs={"net_arch": [8]})
    info = load_bundle(save_bundle(model, None, other, "ppo", tmp_path / "b")).info
    assert info["observation"]["config"]["history_length"] == 3 and len(info["observation"]["names"]) == 18
    assert info["action"]["config"] == {
        "mode": "residual",
        "residual_range_deg": 20.0,
        "schedule_alone_from_pct": 100.0,
        "filter_time_constant_s": 0.0,
        "filter_input": "command",
        "authority": None,
    }
    controller = PolicyController.load(tmp_path / "b", other)
    assert controller.action_cfg.mode == "residual"
    with pytest.raises(ConfigError):
        PolicyController.load(tmp_path / "b", cfg)  # observes 6 entries, not 18


def test_malicious_pickles_in_a_bundle_are_never_run(tmp_path: Path, cfg):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    proof = tmp_path / MARKER_FILE
    # a pickled object array planted in weights.npz: beside the actor's arrays it is never
    # read (only the arrays the architecture names are); in place of one it is refused
    weights = dict(np.load(bundle / "weights.npz"))
    evil = np.empty(1, dtype=object)
    evil[0] = Payload(proof)
    np.savez(bundle / "weights.npz", **weights, evil=evil)
    PolicyController.load(bundle, cfg)
    with pytest.raises(ConfigError, match="weights.npz: array evil holds objects .*refused"):
        load_sb3_policy(bundle)
    first = next(k for k in weights if k.endswith(".weight") and "action_net" not in k)
    np.savez(bundle / "weights.npz", **(weights | {first: evil}))
    with pytest.raises(ConfigError, match="weights.npz: array .* holds objects .*refused"):
        PolicyController.load(bundle, cfg)
    assert not proof.exists()
    # a whole pickle in place of weights.npz, and an SB3 model.zip next to it
    (bundle / "weights.npz").write_bytes(pickle.dumps(Payload(proof)))
    (bundle / "model.zip").write_bytes(pickle.dumps(Payload(proof)))
    with pytest.raises(ConfigError, match="weights.npz: refused"):
        PolicyController.load(bundle, cfg)
    with pytest.raises(ConfigError, match="weights.npz: refused"):
        load_sb3_policy(bundle)
    assert not proof.exists()


def test_a_format_1_bundle_is_refused_without_opening_its_model_zip(tmp_path: Path, cfg):
    old = tmp_path / "old"
    old.mkdir()
    proof = tmp_path / MARKER_FILE
    (old / "model.zip").write_bytes(pickle.dumps(Payload(proof)))
    (old / "bundle.json").write_text(json.dumps({"format_version": 1}))
    with pytest.raises(ConfigError, match="format 1 .*unpickling"):
        PolicyController.load(old, cfg)
    assert not proof.exists()


def test_an_actor_operation_outside_the_known_set_is_refused(tmp_path: Path, cfg):
    bundle = save_bundle(model_with_random_weights("td3"), None, cfg, "td3", tmp_path / "b")
    info = json.loads((bundle / "bundle.json").read_text())
    info["architecture"]["actor_ops"][1] = ["__import__('os').system", "x" * 10_000]
    (bundle / "bundle.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="is not one of this version's") as err:
        load_bundle(bundle)
    assert len(str(err.value)) < 200


def test_a_malformed_bundle_json_is_one_line(tmp_path: Path, cfg):
    bundle = save_bundle(model_with_random_weights("sac"), None, cfg, "sac", tmp_path / "b")
    info = json.loads((bundle / "bundle.json").read_text())
    del info["architecture"]["constructor"]["action_space"]
    (bundle / "bundle.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="bundle.json or weights.npz is malformed"):
        PolicyController.load(bundle, cfg)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"observation": {"names": 5}}, r"observation.names=5: must be a list of names"),
        ({"observation": {"names": ["a"], "config": "x"}}, r"observation.config='x': must be an object"),
        ({"action": None}, r"action=None: must be an object"),
        ({"action": {"config": {"bogus": 1}}}, r"action.config: unknown key 'bogus'; allowed here: .*mode"),
        ({"phase_estimate": 7}, r"phase_estimate=7: must be an object"),
        ({"phase_estimate": {"strike_timing": "late"}}, r"phase_estimate: strike_timing='late'"),
    ],
)
def test_a_malformed_bundle_interface_is_one_line_naming_the_field(tmp_path: Path, cfg, change, words):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    info = json.loads((bundle / "bundle.json").read_text())
    (bundle / "bundle.json").write_text(json.dumps(info | change))
    with pytest.raises(ConfigError, match=words):
        PolicyController.load(bundle, cfg)
    del info["action"]  # every bundle records its action
    (bundle / "bundle.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match=r"action=None: must be an object"):
        PolicyController.load(bundle, cfg)


def test_weights_that_do_not_chain_and_non_finite_action_bounds_are_refused(tmp_path: Path, cfg):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    with np.load(bundle / "weights.npz") as npz:
        weights = dict(npz)
    first = next(k for k in weights if k.endswith(".weight"))
    np.savez(bundle / "weights.npz", **(weights | {first: weights[first][:, :3]}))
    with pytest.raises(ConfigError, match="weights.npz is malformed .*ValueError"):
        PolicyController.load(bundle, cfg)
    np.savez(bundle / "weights.npz", **weights)
    info = json.loads((bundle / "bundle.json").read_text())
    info["architecture"]["constructor"]["action_space"]["low"] = [float("nan")]
    (bundle / "bundle.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="action space .* must be finite"):
        PolicyController.load(bundle, cfg)


GOOD_NORMALISATION = {"mean": [0.0] * 6, "var": [1.0] * 6, "clip_obs": 10.0, "epsilon": 1e-8}


@pytest.mark.parametrize(
    "change, words",
    [
        ({"mean": None}, "normalisation.json:mean=None"),
        ({"mean": [0.0] * 5}, "must be 6 finite numbers"),
        ({"var": [-1.0] * 6}, "variances must be >= 0"),
        ({"clip_obs": "ten"}, "clip_obs=ten"),
        ({"var": [0.0] * 6, "epsilon": 0.0}, r"epsilon=0.0: must be a finite number > 0"),
    ],
)
def test_a_malformed_normalisation_is_refused_at_load_naming_the_field(tmp_path: Path, cfg, change, words):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    (bundle / "normalisation.json").write_text(json.dumps(GOOD_NORMALISATION))
    PolicyController.load(bundle, cfg)
    (bundle / "normalisation.json").write_text(json.dumps(GOOD_NORMALISATION | change))
    with pytest.raises(ConfigError, match=words.replace(".", r"\.")):
        PolicyController.load(bundle, cfg)


@pytest.mark.slow
def test_the_deploy_path_runs_without_torch_sb3_or_gymnasium(tmp_path: Path, cfg):
    """The prototype's host: with torch, SB3 and gymnasium made unimportable, the deployer,
    the sensing pipeline and a policy bundle still import and act (docs/architecture.md)."""
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    code = (
        "import sys; [sys.modules.__setitem__(m, None) for m in ('torch', 'stable_baselines3', "
        "'gymnasium')]; "
        "import hardware.deploy, sensing.pipeline; "
        "import numpy as np; from agents.project_config import load_config; "
        "from agents.registry import make_controller; "
        f"c = make_controller('policy:{bundle}', load_config({str(ROOT / 'configs' / 'paper.yaml')!r})); "
        "c.act_on_observation(np.zeros((1, 6), np.float32)); "
        "print('acted')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == "acted", out.stderr[-2000:]


def test_the_policy_runtime_and_sensing_pipeline_import_none_of_them():
    """Installed or not, importing the numpy policy runtime and the sensing pipeline loads
    neither torch, SB3 nor gymnasium (a fresh interpreter: nothing else imported them first)."""
    code = (
        "import sys, agents.numpy_policy, sensing.pipeline; "
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'gymnasium') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr[-2000:]


def test_single_frame_inference_is_timed(tmp_path: Path, cfg):
    model = model_with_random_weights("ppo", net_arch=[64, 64])
    controller = PolicyController.load(save_bundle(model, None, cfg, "ppo", tmp_path / "b"), cfg)
    timing = inference_microseconds(controller, repeat=3, number=200)
    # a mechanism check: the timer measures both paths (their speed is `ankle bench deploy`'s)
    assert set(timing) >= {"actor_us", "act_us"} and all(0 < v < float("inf") for v in timing.values())


# --- directories swapped whole -------------------------------------------------------------


def write_complete(path: Path, step: int, content: str, swap: str = "") -> None:
    path.mkdir(parents=True)
    (path / "data.txt").write_text(content)
    (path / MARKER).write_text(json.dumps({"step": step, "swap": swap}))


def test_a_kill_between_the_two_renames_leaves_the_newest_readable(tmp_path: Path):
    final = tmp_path / "latest"
    with write_dir(final, 1) as tmp:
        (tmp / "data.txt").write_text("one")
    _, tmp, old = siblings(final)
    write_complete(tmp, 2, "two", swap="1234abcd")

    calls = []

    def rename_then_die(src: Path, dst: Path) -> None:
        if calls:  # the second rename never happens
            raise KeyboardInterrupt
        calls.append(src)
        os.rename(src, dst)

    with pytest.raises(KeyboardInterrupt):
        swap_in(tmp, final, rename=rename_then_die, exchange=lambda a, b: False)
    assert not final.exists() and old.is_dir() and tmp.is_dir()  # the state the issue found
    assert (old / SWAPPING).read_text() == "1234abcd"  # the swap's id, proof that old is its half
    assert complete_dir(final) == tmp
    assert settle(final) == final and (final / "data.txt").read_text() == "two"
    assert not tmp.exists() and not old.exists()


def test_a_kill_in_the_first_swap_of_a_directory_keeps_its_new_half(tmp_path: Path):
    final = tmp_path / "latest"
    _, tmp, old = siblings(final)
    write_complete(tmp, 1, "one", swap="first")

    def die(src: Path, dst: Path) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        swap_in(tmp, final, rename=die, exchange=lambda a, b: False)
    assert (old / SWAPPING).read_text() == "first" and complete_dir(final) == tmp
    assert settle(final) == final and (final / "data.txt").read_text() == "one" and not old.exists()


@pytest.mark.parametrize(
    ("present", "expected"),
    [
        ({"latest": 5, "latest.tmp": None}, "latest"),  # killed while writing the new one
        ({"latest": 5, "latest.tmp": 3}, "latest"),  # killed after an exchange, before cleanup
        ({"latest": 5, "latest.tmp": 6}, "latest"),  # killed before the swap began
        ({"latest.old": (5, "s1"), "latest.tmp": 6}, "latest.tmp"),  # killed between the renames
        ({"latest": 5, "latest.old": 9}, "latest"),  # a hand-made backup never replaces it
        ({"latest.old": 9}, None),  # nor stands in for it
        ({"latest.old": (5, "other"), "latest.tmp": 6}, None),  # another swap's halves
        ({"latest.old": 5, "latest.tmp": 6}, None),  # no swap id: a copy, not a swap
        ({"latest.tmp": None}, None),
    ],
)
def test_only_an_interrupted_swap_of_the_same_directory_falls_back(
    tmp_path: Path, present: dict, expected: str | None
):
    for name, step in present.items():
        if step is None:
            (tmp_path / name).mkdir()
            (tmp_path / name / "data.txt").write_text("partial")
            continue
        step, moving = step if isinstance(step, tuple) else (step, None)
        write_complete(tmp_path / name, step, name, swap="s1" if name == "latest.tmp" else "")
        if moving is not None:
            (tmp_path / name / SWAPPING).write_text(moving)
    found = complete_dir(tmp_path / "latest")
    assert (found.name if found else None) == expected
    settled = settle(tmp_path / "latest")
    assert (settled is not None) == (expected is not None)
    if "latest.old" in present and not isinstance(present["latest.old"], tuple):
        assert (tmp_path / "latest.old" / "data.txt").read_text() == "latest.old"  # left alone


def test_a_hand_made_backup_beside_a_bundle_is_not_loaded_for_it(tmp_path: Path, cfg, capsys):
    best = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "best")
    backup = tmp_path / "best.old"
    save_bundle(model_with_random_weights("sac"), None, cfg, "sac", backup)
    (backup / MARKER).write_text(json.dumps({"step": 10**9, "swap": "x"}))
    assert load_bundle(best).info["algorithm"] == "ppo"
    os.rename(best, tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match=r"best.old beside it is no interrupted swap of it"):
        load_bundle(best)
    # an interrupted swap of best itself: its new half is read, and said so in one line
    (tmp_path / "elsewhere").rename(tmp_path / "best.tmp")
    (tmp_path / "best.tmp" / MARKER).write_text(json.dumps({"step": 7, "swap": "abc"}))
    (backup / SWAPPING).write_text("abc")
    capsys.readouterr()
    assert load_bundle(best).info["algorithm"] == "ppo"
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "interrupted swap" in err and "best.tmp (step 7)" in err


def test_a_first_write_keeps_a_hand_made_backup_of_the_same_name(tmp_path: Path):
    backup = tmp_path / "best.old"
    backup.mkdir()
    (backup / "mine.txt").write_text("backup")
    with write_dir(tmp_path / "best", 1) as tmp:
        (tmp / "data.txt").write_text("one")
    assert (tmp_path / "best" / "data.txt").read_text() == "one"
    assert [p.name for p in backup.iterdir()] == ["mine.txt"]  # untouched, no proof file added
    assert (backup / "mine.txt").read_text() == "backup"


def test_the_atomic_exchange_swaps_in_one_step(tmp_path: Path):
    final = tmp_path / "latest"
    write_complete(final, 1, "one")
    _, tmp, old = siblings(final)
    write_complete(tmp, 2, "two")
    swap_in(tmp, final, rename=lambda a, b: pytest.fail("the exchange needs no rename"))
    assert (final / "data.txt").read_text() == "two" and not tmp.exists() and not old.exists()


def test_a_failure_while_writing_removes_the_tmp_and_keeps_the_old(tmp_path: Path, cfg):
    final = tmp_path / "best"
    with write_dir(final, 1) as tmp:
        (tmp / "data.txt").write_text("one")
    with pytest.raises(RuntimeError), write_dir(final, 2) as tmp:
        (tmp / "data.txt").write_text("half")
        raise RuntimeError("disk full")
    assert not siblings(final)[1].exists() and (final / "data.txt").read_text() == "one"
    model = model_with_random_weights("ppo")
    cfg_bad = cfg.model_copy(deep=True)
    cfg_bad.env.observation.force_sensing = "magnetometer"
    cfg_bad.env.observation.force_model_dir = tmp_path / "missing"
    bundle = save_bundle(model, None, cfg, "ppo", tmp_path / "bundle")
    with pytest.raises(Exception):  # noqa: B017 - whatever the force-model lookup raises
        save_bundle(model, None, cfg_bad, "ppo", tmp_path / "bundle")
    assert not (tmp_path / "bundle.tmp").exists()
    assert load_bundle(bundle).info["algorithm"] == "ppo"


def test_a_failed_file_replacement_leaves_no_temporary_file(tmp_path: Path):
    from agents.atomic_dir import write_file

    target = tmp_path / "out"
    target.mkdir()  # a directory where the file should go: the rename fails
    with pytest.raises(OSError):
        write_file(target, "text")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    write_file(tmp_path / "ok.txt", "text")
    assert (tmp_path / "ok.txt").read_text() == "text" and not (tmp_path / "ok.txt.tmp").exists()


# ---- NaN policies (issue 29, item 4) ---------------------------------------------------------


def test_a_bundle_whose_actor_gives_nan_is_refused_at_load(tmp_path: Path, cfg, capsys):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    with np.load(bundle / "weights.npz") as npz:
        weights = dict(npz)
    first = next(k for k in weights if k.endswith(".weight"))
    nan = weights[first].copy()
    nan[0, 0] = np.nan
    np.savez(bundle / "weights.npz", **(weights | {first: nan}))
    with pytest.raises(ConfigError, match=rf"weights.npz: {first} holds NaN"):
        load_bundle(bundle)
    # deploy held the safe setting and said nothing: now it stops at start-up, one line
    from ankle.cli import main

    ports = ["--sensor-port", "loop://", "--servo-port", "loop://"]
    capsys.readouterr()
    assert main(["deploy", "--controller", f"policy:{bundle}", *ports, "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{first} holds NaN" in err, err
    # finite weights that overflow float32 on a probe observation: two ReLU units go to inf
    # together, and the next layer takes their difference (inf - inf)
    bundle = save_bundle(
        model_with_random_weights("ppo", activation_fn=torch.nn.ReLU), None, cfg, "ppo", tmp_path / "r"
    )
    with np.load(bundle / "weights.npz") as npz:
        weights = dict(npz)
    w1, b1 = weights["mlp_extractor.policy_net.0.weight"].copy(), weights["mlp_extractor.policy_net.0.bias"]
    w2 = weights["mlp_extractor.policy_net.2.weight"].copy()
    w1[:2] = 0.0
    w1[:2, 0] = 3e38
    w2[:, :2] = [1.0, -1.0]
    changed = {"mlp_extractor.policy_net.0.weight": w1, "mlp_extractor.policy_net.2.weight": w2,
               "mlp_extractor.policy_net.0.bias": np.where(np.arange(b1.size) < 2, 0.0, b1).astype(b1.dtype)}
    np.savez(bundle / "weights.npz", **(weights | changed))
    with pytest.raises(ConfigError, match="non-finite action.* on probe observations 'all \\+clip'") as err:
        load_bundle(bundle)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_simulate_and_compare_stop_at_a_non_finite_action_with_one_line(
    tmp_path: Path, cfg, command: str, capsys, monkeypatch
):
    from ankle.cli import main
    from tests.test_compare import tiny_scenario

    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")

    def nan_from_the_second_step(self, obs):  # noqa: ANN001
        calls.append(len(obs))
        return np.full((len(obs), 1), np.nan if len(calls) > 1 else 0.0)

    calls: list[int] = []
    monkeypatch.setattr(PolicyController, "act_on_observation", nan_from_the_second_step)
    out = tmp_path / "out"
    args = {
        "simulate": ["simulate", "--controller", f"policy:{bundle}", "--strides", "1"],
        "compare": ["compare", "--controllers", f"policy:{bundle}", "--jobs", "1",
                    "--scenarios", str(tiny_scenario(tmp_path))],
    }[command]
    capsys.readouterr()
    assert main([*args, "--config", str(ROOT / "configs" / "paper.yaml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    err = err.splitlines()[-1]  # after compare's progress bar
    n = 3 if command == "compare" else 1  # the tiny set runs its three subjects together
    assert f"{n} of {n} actions were NaN or infinite at t=0.010 s" in err, err
    assert len(calls) == 2  # stopped at the first
    assert not (out / "results.csv").exists() and not (out / "trajectory.csv").exists()


# ---- untrusted files in a bundle (issue 29, item 6) ------------------------------------------


def _npy_member(shape: tuple, payload: bytes = b"") -> bytes:
    """An .npy whose header declares `shape` of float32, followed by `payload` only."""
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "<f4", "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue() + payload


def test_an_array_header_declaring_40_gb_is_refused_before_allocating(tmp_path: Path, cfg):
    import tracemalloc
    import zipfile

    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    with np.load(bundle / "weights.npz") as npz:
        weights = dict(npz)
    first = next(k for k in weights if k.endswith(".weight"))
    np.savez(bundle / "weights.npz", **{k: v for k, v in weights.items() if k != first})
    with zipfile.ZipFile(bundle / "weights.npz", "a") as archive:
        archive.writestr(f"{first}.npy", _npy_member((100_000, 100_000)))  # 40 GB declared
        # a zip bomb beside the actor's arrays: 20 MB of zeros compress to 20 kB; never read
        archive.writestr("bomb.npy", _npy_member((5_000_000,), bytes(20_000_000)), zipfile.ZIP_DEFLATED)
    declared = rf"array {first} declares \(100000, 100000\) of float32 .*refused"
    with pytest.raises(ConfigError, match=declared):
        load_bundle(bundle)  # once untraced: the imports it makes are not the arrays
    tracemalloc.start()  # the mechanism, not a wall-clock bound: neither array is ever allocated
    try:
        with pytest.raises(ConfigError, match=declared) as err:
            load_bundle(bundle)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 << 20 and "\n" not in str(err.value)  # not the 40 GB, nor the bomb's 20 MB


def test_an_inflating_array_is_read_no_further_than_the_limit(tmp_path: Path):
    import zipfile

    from configs.untrusted import read_npz

    path = tmp_path / "w.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:  # 2 MB on disk, 4 GB inflated
        archive.writestr("a.npy", _npy_member((2**30,), bytes(2**21)))
    with pytest.raises(ConfigError, match="array a declares .*more than the 64 MiB allowed"):
        read_npz(path, "w.npz", 64 << 20)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:  # a header that lies short
        archive.writestr("a.npy", _npy_member((1000,), bytes(100)))
    with pytest.raises(ConfigError, match="array a is truncated"):
        read_npz(path, "w.npz", 64 << 20)


@pytest.mark.parametrize("plant", ["dev_zero", "fifo", "outside", "loop", "huge", "deep"])
def test_a_bundle_file_that_would_hang_or_exhaust_memory_is_refused_in_one_line(
    tmp_path: Path, cfg, plant: str
):
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    target = bundle / "bundle.json"
    target.unlink()
    if plant == "dev_zero":
        target.symlink_to("/dev/zero")
        words = "bundle.json is a symlink out of the directory"
    elif plant == "fifo":
        os.mkfifo(target)
        words = "bundle.json is not a regular file or directory"
    elif plant == "outside":
        (tmp_path / "elsewhere.json").write_text("{}")
        (bundle / "config.yaml").unlink()
        (bundle / "config.yaml").symlink_to(tmp_path / "elsewhere.json")
        target.write_text("{}")
        words = "config.yaml is a symlink out of the directory"
    elif plant == "loop":
        target.symlink_to(bundle / "other.json")
        (bundle / "other.json").symlink_to(target)
        words = "is a symlink loop; refused"
    elif plant == "huge":
        with target.open("wb") as f:
            f.truncate(40 << 30)  # sparse: 40 GB claimed, nothing on disk
        words = "bundle.json: 40 GiB, more than the 16 MiB allowed; refused unread"
    else:
        target.write_text("[" * 200_000 + "]" * 200_000)
        words = "bundle.json: JSON nested too deeply"
    with pytest.raises(ConfigError, match=words) as err:
        load_bundle(bundle)
    assert "\n" not in str(err.value)
    if plant in ("dev_zero", "fifo", "outside", "loop"):  # deploy reads the bundle's config.yaml first
        from agents.bundle import bundle_dir_of

        with pytest.raises(ConfigError, match=words):
            bundle_dir_of(str(bundle))


def test_a_fifo_or_device_given_as_a_json_file_is_refused_without_blocking(tmp_path: Path):
    from configs.untrusted import read_json_file

    fifo = tmp_path / "state.json"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="not a regular file"):
        read_json_file(fifo, "state.json")  # no writer: a blocking open would never return
    with pytest.raises(ConfigError, match="not a regular file"):
        read_json_file(Path("/dev/zero"), "/dev/zero")


def test_a_bundle_that_recorded_the_observations_own_heel_strike_threshold_still_loads(tmp_path: Path):
    """Bundles once recorded env.observation.heel_strike_threshold_N, a copy of the phase
    estimator's threshold that the observation now reads itself: the key is dropped on loading."""
    cfg = load_config(ROOT / "configs" / "paper.yaml")
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    info = json.loads((bundle / "bundle.json").read_text())
    info["observation"]["config"]["heel_strike_threshold_N"] = 50.0
    (bundle / "bundle.json").write_text(json.dumps(info))
    controller = PolicyController.load(bundle, cfg)
    assert "heel_strike_threshold_N" not in controller.info["observation"]["config"]
