"""Every config composes, validates, and feeds constructors whose arguments it matches."""

from __future__ import annotations

import pickle

import pytest
import torch
from hydra.utils import get_object
from omegaconf import OmegaConf

from tests.integration.helpers import CONFIGS, REPLAY_SCHEMES, cli, compose_config
from torchrl_impper.config_nodes import REPLAY_COMPONENTS, constructor_signature
from torchrl_impper.replay.checks import OptionError
from torchrl_impper.train import check_run, compose_job
from torchrl_impper.trainers import config
from torchrl_impper.trainers.config import validate

GROUPS = {
    group.name: sorted(p.stem for p in group.glob("*.yaml") if p.stem != "base")
    for group in CONFIGS.iterdir()
    if group.is_dir()
}


GYMNASIUM = ("classic", "mujoco")  # the env kinds whose tasks gymnasium registers with their limits


def algo_for(env: str) -> str:
    return "ddpg" if OmegaConf.load(CONFIGS / "env" / f"{env}.yaml").kind == "mujoco" else "dqn"


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        [f"{group}={option}"]
        for group, options in GROUPS.items()
        for option in options
        if group not in ("env",)
    ]
    + [[f"env={env}", f"algo={algo_for(env)}"] for env in GROUPS["env"]],
    ids=lambda o: ",".join(o),
)
def test_every_config_composes_and_validates(overrides):
    if overrides[0].startswith("experiment=paper_mujoco"):
        overrides = [*overrides, "env=hopper"]
    cfg = compose_config(*overrides)
    validate(cfg)
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)


def test_walks_every_group():
    assert {"algo", "env", "replay", "experiment", "debug"} <= set(GROUPS)
    assert len(GROUPS["env"]) >= 19


def test_every_replay_node_matches_its_class():
    """Each component's keys are arguments of its ``_target_``, and every shared field of
    base.yaml reaches some scheme's component (by interpolation) or the trainer."""
    interpolated = set()
    for scheme in REPLAY_SCHEMES:
        replay = compose_config(f"replay={scheme}").replay
        for name in REPLAY_COMPONENTS:
            node = replay[name]
            keys = {key for key in node if not key.startswith("_")}
            assert keys <= set(constructor_signature(get_object(node._target_)).parameters), node._target_
            raw = OmegaConf.to_container(node, resolve=False)
            interpolated |= {v[4:-1] for v in raw.values() if isinstance(v, str) and v.startswith("${..")}
    read_by_the_trainer = {"name", "batch_size", "beta_end", "backend", "tree", "n_steps", "memory"}
    shared = set(OmegaConf.load(CONFIGS / "replay" / "base.yaml")) - set(REPLAY_COMPONENTS)
    assert shared - read_by_the_trainer == interpolated


# a value each shared field's readers must refuse (from the definitions: alpha >= 0 and finite,
# beta in [0, 1], eps > 0, step counts >= 1); capacity is the trainer's (validate checks it)
BAD_SHARED = {
    "alpha": "nan",
    "beta": "1.5",
    "eps": "0",
    "refit_every": "0",
    "predict_every": "0",
    "refresh_every": "0",
    "sweep_batch_size": "0",
}
GOOD_SHARED = {"alpha": "0.5", "beta": "0.5", "eps": "0.001"} | dict.fromkeys(list(BAD_SHARED)[3:], "7")


@pytest.mark.parametrize("scheme", REPLAY_SCHEMES)
def test_a_bad_shared_field_is_refused_by_the_component_that_reads_it(scheme):
    """One check per value, by its owner: replay.alpha=nan under replay=per is refused by the
    sampler (TorchRL's PrioritizedSampler alone would take it), named by the field it came from; a
    field the scheme does not read (replay.refit_every=0 under replay=per) is refused with its
    reader's check."""
    replay = compose_config(f"replay={scheme}").replay
    readers = {}
    for name in REPLAY_COMPONENTS:
        for key, raw in OmegaConf.to_container(replay[name], resolve=False).items():
            if isinstance(raw, str) and raw.startswith("${.."):
                readers[raw[4:-1]] = (name, key)
    assert readers.keys() - BAD_SHARED.keys() <= {"capacity"}, scheme
    for field, (component, key) in readers.items():
        if field == "capacity":
            continue
        with pytest.raises(ValueError, match=rf"^replay\.{field} \(replay\.{component}'s {key}\): "):
            validate(compose_config(f"replay={scheme}", f"replay.{field}={BAD_SHARED[field]}"))
    for field in BAD_SHARED.keys() - readers.keys():  # read by another scheme: refused all the same
        with pytest.raises(
            ValueError, match=rf"^replay\.{field} \(read by no component of replay={scheme}\): "
        ):
            validate(compose_config(f"replay={scheme}", f"replay.{field}={BAD_SHARED[field]}"))
        validate(compose_config(f"replay={scheme}", f"replay.{field}={GOOD_SHARED[field]}"))  # unread: taken


def test_the_field_is_the_refused_options_not_a_word_of_the_message():
    """Issue #47: the shared field a refusal names comes from the error's ``option`` (the check
    was passed the argument's name), never from parsing the message."""
    node = compose_config("replay=per").replay.sampler  # alpha: ${..alpha}
    named = config._source(node, "replay.sampler", OptionError("alpha", "the exponent is out of range"))
    assert named == "replay.alpha (replay.sampler's alpha)"
    assert config._source(node, "replay.sampler", ValueError("alpha must be >= 0")) == "replay.sampler"
    assert config._source(node, "replay.sampler", OptionError("resort_after", "...")) == "replay.sampler"


def test_an_option_error_survives_pickling():
    """A check that refuses inside a Ray replay actor reaches the driver pickled."""
    back = pickle.loads(pickle.dumps(OptionError("alpha", "alpha must be a finite number >= 0")))
    assert isinstance(back, ValueError) and (back.option, str(back)) == (
        "alpha",
        "alpha must be a finite number >= 0",
    )


def test_one_eps_reaches_every_sampler_that_takes_one():
    """The prioritized samplers and LaBER's: none keeps its constructor's own default."""
    for scheme in REPLAY_SCHEMES:
        sampler = compose_config(f"replay={scheme}", "replay.eps=0.001").replay.sampler
        assert sampler.get("eps", "no eps") in (0.001, "no eps"), scheme
        takes_eps = "eps" in constructor_signature(get_object(sampler._target_)).parameters
        assert ("eps" in sampler) == takes_eps, scheme


def test_replay_base_is_not_a_scheme():
    with pytest.raises(ValueError, match="replay=base is the fields the replay schemes share"):
        validate(compose_config("replay=base"))


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("replay.alpha=-1", r"replay.alpha \(replay.sampler's alpha\): alpha .*alpha=-1"),
        ("replay.alpha=nan", r"replay.alpha \(replay.sampler's alpha\): .*alpha=nan"),
        ("replay.eps=0", r"replay.eps \(replay.sampler's eps\): .*eps=0"),
        ("replay.beta=1.5", r"replay.beta \(replay.sampler's beta\): .*beta=1.5"),
        ("replay.refit_every=0", r"replay.refit_every \(replay.schedule's refit_every\): .*refit_every=0"),
        ("replay.beta_end=nan", r"replay.beta_end=nan must be in \[0, 1\]"),
        ("+replay.loss.tau_max=nan", r"replay.loss: tau_max must be >= tau_min, got tau_max=nan"),
        ("replay.loss.tau_min=-1", r"replay.loss: tau_min must be >= 0"),
        ("replay.sampler.rho_sum=1.0", r"replay.sampler: rho_sum .*rho_sum=1.0"),
        ("replay.sampler.feature=size", r"replay.sampler: feature must be one of .*'size'"),
        (
            "replay.sampler._target_=torchrl.data.NoSampler",
            "replay.sampler._target_='torchrl.data.NoSampler'",
        ),
        ("+replay.loss.tau_mn=1", "replay.loss: torchrl_impper.ImpPERLoss does not take these arguments"),
        ("replay.schedule.sweep_fraction=0", r"replay.schedule: sweep_fraction must be .*sweep_fraction=0"),
        ("replay.schedule.sweep_fraction=1.5", r"replay.schedule: .*sweep_fraction=1.5"),
        ("replay.schedule.sweep_fraction=nan", r"replay.schedule: .*sweep_fraction=nan"),
        ("algo.gamma=1.5", "algo.gamma=1.5"),
        ("compile.compile_mode=fast", r"compile.compile_mode='fast' is not one of"),
        (
            "compile.compile=false compile.compile_mode=max-autotune",
            r"compile_mode=max-autotune is read only when compiling",
        ),
        ("compile.guards=none", r"compile.guards='none' is not one of"),
        (
            "compile.compile=false compile.guards=tensors",
            r"compile.guards=tensors .* add compile.compile=true",
        ),
    ],
)
def test_bad_values_fail_validation(override, match):
    with pytest.raises(ValueError, match=match):
        validate(compose_config(*override.split(" ")))


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (
            ("+collector.total_frame=3000",),
            r"^collector.total_frame is read by no .* did you mean collector.total_frames\?$",
        ),
        (("+seeds=1",), r"^seeds is read by no part of the run .*: did you mean seed\?$"),
        (("+algo.eps_frame=10",), r"did you mean algo.eps_frames\?$"),
        (
            ("algo=ddpg", "env=inverted_pendulum", "+algo.eps_frames=10"),
            r"^algo.eps_frames is read by no part",
        ),
        (("+zzzq=1",), r"^zzzq is read by no part of the run \(a key added with \+\): drop it$"),
    ],
)
def test_a_key_no_part_of_the_run_reads_is_refused(overrides, match):
    """``+key=value`` gets past Hydra's struct mode; a key no schema declares is refused, naming
    the nearest declared one (issue #46: ``+collector.total_frame=3000`` started a full run)."""
    with pytest.raises(ValueError, match=match):
        validate(compose_config(*overrides))


def test_hydras_own_node_is_not_an_unknown_key():
    """A job composed with Hydra's config (a sweep's, ``compose_job(with_hydra=True)``) carries
    ``hydra``, which the run's schema does not declare and the check leaves alone."""
    validate(compose_job(["replay=per"], with_hydra=True))


@pytest.mark.parametrize(
    ("preset", "launcher"),
    [
        ("impper_joblib", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"),
        ("impper_slurm", "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"),
        ("impper_ray", "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"),
    ],
)
def test_launcher_presets_compose_onto_their_plugins(preset, launcher):
    from hydra import compose, initialize_config_dir

    from torchrl_impper.train import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"hydra/launcher={preset}"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_ == launcher
    if preset == "impper_slurm":  # the plugin's schema underneath: its fields are all there
        assert cfg.hydra.launcher.partition is None and cfg.hydra.launcher.cpus_per_task == 4


def test_type_errors_fail_at_compose():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        compose_config("seed=abc")
    with pytest.raises(ConfigCompositionException):
        compose_config("replay.alhpa=0.5")
    with pytest.raises(ConfigCompositionException):  # DQN's epsilon horizon is not DDPG's
        compose_config("algo=ddpg", "algo.eps_frames=1000")


@pytest.mark.slow
def test_help_lists_only_the_algorithms_among_the_algo_choices():
    proc = cli("--help")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "algo: ddpg, dqn, sac, td3\n" in proc.stdout
    assert "schema" not in proc.stdout.split("== Config ==")[0]


def test_an_env_name_with_a_slash_names_one_run_folder():
    from hydra import compose, initialize_config_dir

    from torchrl_impper.train import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=minatar_breakout"], return_hydra_config=True)
    folder = cfg.hydra.run.dir
    assert folder.endswith("_dqn_MinAtar-Breakout-v0_impper_s0") and folder.count("/") == 2, folder


GYMNASIUM_TASKS = [
    env for env in GROUPS["env"] if OmegaConf.load(CONFIGS / "env" / f"{env}.yaml").kind in GYMNASIUM
]


@pytest.mark.parametrize("env", GYMNASIUM_TASKS)
def test_each_env_group_carries_its_evaluation_defaults(env):
    """Without a preset, evaluation stops at the task's solved score and its time limit (DDPG on
    InvertedPendulum: 950 and 1,000, not CartPole's 475 and 500)."""
    import gymnasium as gym

    cfg = compose_config(f"env={env}", f"algo={algo_for(env)}")
    spec = gym.spec(cfg.env.name)
    assert cfg.eval.stop_return == spec.reward_threshold
    assert cfg.eval.max_steps == spec.max_episode_steps


@pytest.mark.parametrize(("noise_frames", "expected"), [(None, [1.0, 1.0, 1.0]), (200, [1.0, 0.55, 0.1])])
def test_the_ou_scale_anneals_linearly_over_noise_frames_or_not_at_all(noise_frames, expected):
    """TorchRL's OU scale eps falls linearly from 1 to 0.1 over algo.noise_frames env steps; null
    keeps it at 1, the paper's OU process (Table 2 gives theta and sigma, no annealing), which
    experiment=paper_mujoco sets."""
    from torchrl_impper.envs import make_env
    from torchrl_impper.trainers.ddpg import make_ddpg_agent

    cfg = compose_config(
        "experiment=paper_mujoco", "env=inverted_pendulum", f"algo.noise_frames={noise_frames or 'null'}"
    )
    assert compose_config("experiment=paper_mujoco").algo.noise_frames is None
    validate(cfg)
    env = make_env(cfg.env, seed=0)
    agent = make_ddpg_agent(cfg, env, lambda loss, **_: loss)
    env.close()
    noise = agent.policy[-1]
    scales = [float(noise.eps)]
    for _ in range(2):
        agent.exploration_step(100)
        scales.append(float(noise.eps))
    assert scales == pytest.approx(expected, abs=1e-5)  # float32 steps of (1 - 0.1) / noise_frames


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize(
    ("algo", "env"), [("dqn", "cartpole"), *((a, "inverted_pendulum") for a in ("ddpg", "td3", "sac"))]
)
def test_algo_fused_adam_reaches_every_optimiser(algo, env, fused):
    """``algo.fused_adam`` (true by default) picks PyTorch's fused Adam kernel or its default loop
    (the arithmetic of the runs before #32) in every parameter group the agent steps, the
    grouped ones (DDPG's and SAC's ``group_optimizers``) and TD3's two included."""
    from torchrl_impper.envs import make_env
    from torchrl_impper.trainers.ddpg import make_ddpg_agent
    from torchrl_impper.trainers.dqn import make_dqn_agent
    from torchrl_impper.trainers.sac import make_sac_agent
    from torchrl_impper.trainers.td3 import make_td3_agent

    makers = {"dqn": make_dqn_agent, "ddpg": make_ddpg_agent, "td3": make_td3_agent, "sac": make_sac_agent}
    assert compose_config(f"algo={algo}").algo.fused_adam is True
    cfg = compose_config(f"algo={algo}", f"env={env}", f"algo.fused_adam={str(fused).lower()}")
    validate(cfg)
    environment = make_env(cfg.env, seed=0)
    agent = makers[algo](cfg, environment, lambda loss, **_: loss)
    environment.close()
    optimisers = [agent.optimizer.critic, agent.optimizer.actor] if algo == "td3" else [agent.optimizer]
    groups = [group for optimiser in optimisers for group in optimiser.param_groups]
    assert len(groups) == {"dqn": 1, "ddpg": 2, "td3": 2, "sac": 3}[algo]
    assert [bool(group["fused"]) for group in groups] == [fused] * len(groups)
    assert all(isinstance(optimiser, torch.optim.Adam) for optimiser in optimisers)


@pytest.mark.parametrize(
    ("argument", "line"),
    [
        (
            "replay=perr",
            r"^replay=perr is not an option of replay \(one of: .*uniform\); did you mean replay=per\?$",
        ),
        (
            "algo=dqnn",
            r"^algo=dqnn is not an option of algo \(one of: ddpg, dqn, sac, td3\); did you mean algo=dqn\?$",
        ),
        (
            "env=does_not_exist",
            r"^env=does_not_exist is not an option of env \(one of: acrobot, .*walker2d\)$",
        ),
        (
            "collector.total_frame=3000",
            r"^collector.total_frame is not a key of the config: did you mean "
            r"collector.total_frames\?$",
        ),
        ("seed=", r"^seed: Value '' of type 'str' could not be converted to Integer$"),
        (
            "eval.episodes=1.5",
            r"^eval.episodes: Value '1.5' of type 'float' could not be converted to Integer$",
        ),
    ],
)
def test_hydras_composition_errors_are_one_line_with_what_to_type(argument, line):
    """Hydra printed these as blocks (25 options and the search path; a 6-line conversion
    error) or advised ``+key=value``, which adds a key nothing reads (issue #46)."""
    with pytest.raises(ValueError, match=line):
        check_run([argument])
