"""TorchRL's own DQNTrainer and SACTrainer train with Imp-PER, selected by config overrides.

Each test composes a TorchRL user's config (TorchRL's ConfigStore groups, PER as the replay)
with Hydra's compose API, applies the override set that docs/api.md gives, instantiates
``cfg.trainer`` and trains a few hundred frames, while probe ops on the trainer check that

(a) the schedule swept, before the draw of the step that swept (``process_optim_batch`` order);
(b) the trainer's own priority update stored ``(|d| + eps) ** alpha`` with ``|d|`` the fresh TD
    error of the sampled batch, recomputed here from the inner TorchRL loss;
(c) the loss was weighted: the trainer's loss output carries Imp-PER's diagnostics, and the
    weighted loss differs from the unweighted mean.
"""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize
from hydra.core.config_store import ConfigStore
from hydra.utils import instantiate
from omegaconf import OmegaConf
from omegaconf.errors import MissingMandatoryValue

from torchrl_impper import ImpPERSampler, RankImpPERSampler, TimestampWriter, impper_state
from torchrl_impper.integrations import ImpPERScheduleHook
from torchrl_impper.integrations.configs import register_impper_configs

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::FutureWarning")

REFIT_EVERY, PREDICT_EVERY = 20, 5  # optimisation steps (K, D)

_ENV = {  # the env node of TorchRL's own trainer examples: StepCounter + RewardSum around GymEnv
    "base_env": {"env_name": "MISSING"},
    "transform": {"transforms": ["${transform0}", "${transform1}"]},
}
_REPLAY = {  # PER as a TorchRL user configures it (TorchRL's config leaves eps and reduction None)
    "storage": {"max_size": 1_000},
    "sampler": {"max_capacity": 1_000, "alpha": 0.6, "beta": 0.4, "eps": 1e-8, "reduction": "max"},
    "batch_size": 32,
}
_TRAINER = {
    "collector": "${collector}",
    "optimizer": "${optimizer}",
    "replay_buffer": "${replay_buffer}",
    "target_net_updater": "${target_net_updater}",
    "loss_module": "${loss}",
    "logger": None,
    "total_frames": "${collector.total_frames}",
    "save_trainer_file": None,
    "optim_steps_per_batch": 4,
    "progress_bar": False,
    "seed": 0,
}


def _user_config(defaults: list, **nodes) -> dict:
    head = [
        {"transform@transform0": "step_counter"},
        {"transform@transform1": "reward_sum"},
        {"env@training_env": "transformed_env"},
        {"env@training_env.base_env": "gym"},
        {"transform@training_env.transform": "compose"},
    ]
    tail = [
        {"collector@collector": "sync"},
        {"replay_buffer@replay_buffer": "tensordict"},
        {"storage@replay_buffer.storage": "lazy_tensor"},
        {"writer@replay_buffer.writer": "round_robin"},
        {"sampler@replay_buffer.sampler": "prioritized"},
        {"optimizer@optimizer": "adam"},
        "_self_",
    ]
    base = {
        "transform0": {"max_steps": 200},
        "transform1": {"in_keys": ["reward"], "out_keys": ["reward_sum"]},
        "replay_buffer": _REPLAY,
        "optimizer": {"lr": 1e-3},
    }
    return {"defaults": head + defaults + tail, **base, **nodes}


USER_DQN = _user_config(
    [
        {"network@networks.qvalue_network": "mlp"},
        {"model@models.qvalue_model": "qvalue"},
        {"loss@loss": "dqn"},
        {"target_net_updater@target_net_updater": "hard"},
        {"trainer@trainer": "dqn"},
    ],
    training_env={**_ENV, "base_env": {"env_name": "CartPole-v1"}},
    networks={"qvalue_network": {"in_features": 4, "out_features": 2, "num_cells": [32, 32]}},
    models={
        "qvalue_model": {
            "in_keys": ["observation"],
            "out_keys": ["action_value"],
            "action_space": "one-hot",
            "network": "${networks.qvalue_network}",
        }
    },
    # a partial: DQNTrainer hands it trainer.value_network
    loss={
        "delay_value": True,
        "double_dqn": True,
        "action_space": "one-hot",
        "gamma": 0.99,
        "_partial_": True,
    },
    target_net_updater={"value_network_update_interval": 50},  # optimisation steps
    collector={
        "create_env_fn": "${training_env}",
        "frames_per_batch": 16,
        "total_frames": 400,
        "init_random_frames": 96,
        "_partial_": True,
    },
    trainer={**_TRAINER, "value_network": "${models.qvalue_model}", "annealing_num_steps": 400},
)

USER_SAC = _user_config(
    [
        {"network@networks.policy_network": "mlp"},
        {"network@networks.qvalue_network": "mlp"},
        {"model@models.policy_model": "tanh_normal"},
        {"model@models.qvalue_model": "value"},
        {"loss@loss": "sac"},
        {"target_net_updater@target_net_updater": "soft"},
        {"trainer@trainer": "sac"},
    ],
    training_env={**_ENV, "base_env": {"env_name": "Pendulum-v1"}},
    networks={
        "policy_network": {"in_features": 3, "out_features": 2, "num_cells": [32, 32]},
        "qvalue_network": {"in_features": 4, "out_features": 1, "num_cells": [32, 32]},
    },
    models={
        "policy_model": {
            "in_keys": ["observation"],
            "param_keys": ["loc", "scale"],
            "out_keys": ["action"],
            "return_log_prob": True,
            "network": "${networks.policy_network}",
        },
        "qvalue_model": {
            "in_keys": ["observation", "action"],
            "out_keys": ["state_action_value"],
            "network": "${networks.qvalue_network}",
        },
    },
    # a built loss (as TorchRL's SAC example): SACTrainer syncs the collector from its actor
    loss={
        "actor_network": "${models.policy_model}",
        "qvalue_network": "${models.qvalue_model}",
        "loss_function": "l2",
        "gamma": 0.99,
    },
    target_net_updater={"tau": 0.005},
    collector={
        "create_env_fn": "${training_env}",
        "policy": "${models.policy_model}",
        "frames_per_batch": 16,
        "total_frames": 320,
        "init_random_frames": 96,
        "_partial_": True,
    },
    trainer={**_TRAINER, "optim_steps_per_batch": 3},
)

# The override sets of docs/api.md ("In TorchRL's own trainers").
COMMON_OVERRIDES = [
    "sampler@replay_buffer.sampler=impper",
    "writer@replay_buffer.writer=timestamp",
    "+loss@impper_loss=impper",
    "impper_loss.loss_module=${loss}",
    "trainer.loss_module=${impper_loss}",
    "+hook@impper_schedule=impper_schedule",
    f"impper_schedule.refit_every={REFIT_EVERY}",
    f"impper_schedule.predict_every={PREDICT_EVERY}",
    "trainer.hooks=[${impper_schedule}]",
]
DQN_OVERRIDES = [*COMMON_OVERRIDES, "target_net_updater=impper_hard"]
SAC_OVERRIDES = [*COMMON_OVERRIDES, "target_net_updater=impper_soft"]

# What each inner TorchRL loss writes under its priority key, and the loss key Imp-PER weights
# (torchrl_impper/objectives/adapters.py): DQN (pred - target)^2, SAC |pred - target|.
ABS_TD = {"dqn": lambda written: written.clamp_min(0).sqrt(), "sac": lambda written: written}
WEIGHTED_KEY = {"dqn": "loss", "sac": "loss_qvalue"}


@pytest.fixture(scope="module", autouse=True)
def configs():
    register_impper_configs()
    store = ConfigStore.instance()
    store.store(name="torchrl_user_dqn", node=USER_DQN)
    store.store(name="torchrl_user_sac", node=USER_SAC)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _compose(name: str, overrides: list[str]):
    with initialize(version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


class Probe:
    """Ops on the trainer that record, at every optimisation step, what (a)-(c) check.

    Registered after the trainer's own ops: ``process_optim_batch`` right after its sample (the
    RNG state the loss starts from, the sweep count and the drawn ``impper_state``), ``post_loss``
    right after its priority update (the stored tree values against a recomputation),
    ``post_optim_complete_log`` (the averaged loss output).
    """

    def __init__(self, trainer, hook: ImpPERScheduleHook, algo: str):
        self.trainer, self.hook, self.algo = trainer, hook, algo
        self.wrapper = trainer.loss_module
        self.inner = trainer.loss_module.loss_module
        self.sampler = trainer.replay_buffer.sampler
        self.steps = self.sweeps_seen = 0
        self.sweep_draws: list[tuple[float, float]] = []  # (drawn Z~, that sweep's exact sum)
        self.priority_errors: list[float] = []
        self.weighted_unweighted: list[tuple[float, float]] = []
        self.loss_outputs: list[dict[str, float]] = []
        trainer.register_op("process_optim_batch", self.after_sample)
        trainer.register_op("post_loss", self.after_priority_update)
        trainer.register_op("post_optim_complete_log", self.after_optim_steps)

    def after_sample(self, batch):
        self.rng = torch.get_rng_state()  # the loss draws from here (SAC samples next actions)
        self.drawn = batch.clone()  # the loss writes into its batch (SAC: the actor's outputs)
        if self.hook.sweeps > self.sweeps_seen:
            self.sweeps_seen = self.hook.sweeps
            drawn = float(impper_state(batch)["predicted_sum"][0])
            self.sweep_draws.append((drawn, self.hook.last_sweep["exact_sum"]))
        return batch

    def _replay(self, module):
        """``module`` on a copy of the drawn batch, from the RNG state the trainer's loss met."""
        now = torch.get_rng_state()
        torch.set_rng_state(self.rng)
        try:
            with torch.no_grad():
                copy = self.drawn.clone()
                return module(copy), copy
        finally:
            torch.set_rng_state(now)

    def after_priority_update(self, batch):
        self.steps += 1
        per_sample, copy = self._replay(self.inner)  # reduction="none": per item
        abs_td = ABS_TD[self.algo](copy.get(self.inner.tensor_keys.priority).reshape(len(copy), -1)).amax(-1)
        expected = (abs_td.double() + self.sampler.eps) ** self.sampler.alpha
        # a slot drawn twice keeps its last write (SAC's |d| differs between the two draws)
        index = batch["index"].numpy()
        last = {slot: position for position, slot in enumerate(index.tolist())}
        slots, positions = torch.tensor(list(last)), torch.tensor(list(last.values()))
        expected = expected[positions]
        stored = torch.from_numpy(self.sampler.stored_priorities(slots))
        self.priority_errors.append(float(((stored - expected).abs() / expected).max()))
        key = WEIGHTED_KEY[self.algo]
        weighted, _ = self._replay(self.wrapper)
        self.weighted_unweighted.append((float(weighted[key]), float(per_sample[key].mean())))
        return batch

    def after_optim_steps(self, optim_steps, average_losses):
        self.loss_outputs.append({k: float(v) for k, v in average_losses.items()})


def _train(name: str, overrides: list[str], algo: str):
    cfg = _compose(name, overrides)
    torch.manual_seed(0)  # the networks are built before the trainer seeds
    trainer = instantiate(cfg.trainer)
    hook = trainer._modules["impper_schedule"]
    probe = Probe(trainer, hook, algo)
    trainer.train()
    return trainer, hook, probe


def _check_trained_with_impper(trainer, hook, probe):
    sampler = trainer.replay_buffer.sampler
    assert isinstance(sampler, ImpPERSampler) and isinstance(trainer.replay_buffer.writer, TimestampWriter)
    assert probe.steps >= 2 * REFIT_EVERY
    # (a) swept at step 1 and every K steps, each sweep before that step's draw
    assert sampler.fallback is None
    assert hook.sweeps == 1 + probe.steps // REFIT_EVERY == hook.schedule.steps // REFIT_EVERY + 1
    assert len(probe.sweep_draws) == hook.sweeps
    for drawn, exact in probe.sweep_draws:
        assert drawn == pytest.approx(exact, rel=1e-9)
    assert trainer._log_dict["impper/sweeps"][-1] == hook.sweeps
    # (b) the stored priorities are (|d| + eps)^alpha of the fresh |d|
    assert len(probe.priority_errors) == probe.steps
    assert max(probe.priority_errors) < 1e-5
    # (c) weighted: Imp-PER's diagnostics in the trainer's loss output, and not the plain mean
    for out in probe.loss_outputs:
        assert {"w_mean", "v_mean", "weight_mean", "ess", "clip_fraction"} <= set(out)
        assert out["weight_mean"] != pytest.approx(1.0)
    assert all(w != pytest.approx(u, rel=1e-4) for w, u in probe.weighted_unweighted)


def test_dqn_trainer_trains_with_impper(one_thread):
    trainer, hook, probe = _train("torchrl_user_dqn", DQN_OVERRIDES, "dqn")
    assert type(trainer).__name__ == "DQNTrainer"
    _check_trained_with_impper(trainer, hook, probe)


def test_sac_trainer_trains_with_impper(one_thread):
    trainer, hook, probe = _train("torchrl_user_sac", SAC_OVERRIDES, "sac")
    assert type(trainer).__name__ == "SACTrainer"
    _check_trained_with_impper(trainer, hook, probe)


def test_dqn_trainer_trains_with_rank_based_impper(one_thread):
    """The same override set with the rank sampler and its correction (issue #36): the hook
    sweeps the rank sketch at step 1 and every K steps, every batch carries what the correction
    reads, and the loss is weighted."""
    overrides = [o.replace("sampler=impper", "sampler=impper_rank") for o in DQN_OVERRIDES]
    cfg = _compose("torchrl_user_dqn", [*overrides, "impper_loss.correction=impper_rank"])
    torch.manual_seed(0)
    trainer = instantiate(cfg.trainer)
    drawn = []
    trainer.register_op("process_optim_batch", lambda batch: drawn.append(batch.clone()) or batch)
    trainer.train()
    sampler, hook = trainer.replay_buffer.sampler, trainer._modules["impper_schedule"]
    assert isinstance(sampler, RankImpPERSampler) and sampler.fallback is None
    assert hook.sweeps == 1 + hook.schedule.steps // REFIT_EVERY and hook.sweeps >= 3
    assert trainer._log_dict["impper/sweeps"][-1] == hook.sweeps
    assert all({"rank_sketch", "impper_state", "stored_probability"} <= set(b.keys()) for b in drawn)
    assert {"w_mean", "v_mean", "weight_mean"} <= set(trainer._log_dict)
    assert any(w != pytest.approx(1.0) for w in trainer._log_dict["weight_mean"])
    # the priority updates reached the sampler: ranks were re-sorted from the loss's |d|
    assert sampler.stored_keys().max() < 1.0 or sampler.stored_keys().min() != sampler.stored_keys().max()


def test_the_user_configs_train_without_impper(one_thread):
    """The configs the overrides start from are plain TorchRL: PER, no Imp-PER component."""
    cfg = _compose("torchrl_user_dqn", [])
    assert cfg.replay_buffer.sampler._target_.endswith("PrioritizedSampler")
    assert "impper" not in OmegaConf.to_yaml(cfg)
    torch.manual_seed(0)
    trainer = instantiate(cfg.trainer)
    trainer.train()
    assert trainer._log_dict["loss"] and "w_mean" not in trainer._log_dict


def test_missing_schedule_periods_fail_with_their_names():
    cfg = _compose("torchrl_user_dqn", [o for o in DQN_OVERRIDES if "_every=" not in o])
    with pytest.raises(MissingMandatoryValue, match="refit_every"):
        OmegaConf.to_container(cfg.impper_schedule, throw_on_missing=True)


def test_impper_train_composes_after_torchrl_registered_its_configs():
    """TorchRL's ConfigStore (registered on importing the integrations) has logger/csv etc.:
    impper-train's config must not pick them up as schemas."""
    import torchrl_impper.integrations.configs  # noqa: F401  (registers TorchRL's configs)
    from tests.integration.helpers import compose_config

    cfg = compose_config("debug=smoke", "logger.backend=tensorboard")
    assert cfg.logger.backend == "tensorboard"
