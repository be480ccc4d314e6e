"""A gymnasium environment's state as data: what an exact resume needs, without pickle.

A checkpoint keeps the training environment mid-episode (``trainers/checkpoints.py:EnvState``).
Pickling the env object would let whoever writes a checkpoint run code on whoever loads it, so
each layer of the env (its wrappers, outermost first, then the env itself) is saved as numbers,
strings, lists and numpy arrays and put back into a freshly built env of the same config. What
each layer needs is one row of :data:`LAYER_STATES`, keyed by the layer's class (or a base):

* ``TimeLimit``: the steps taken in the episode; ``OrderEnforcing``: whether it was reset;
* classic control (CartPole, Acrobot, MountainCar) and the Blind Cliffwalk: ``state`` (and
  CartPole's ``steps_beyond_terminated``) and the state of the ``np_random`` generator that
  draws the next episode's start;
* MuJoCo (every ``MujocoEnv``): MuJoCo's integration state, ``mj_getState`` with
  ``mjSTATE_INTEGRATION`` (time, ``qpos``, ``qvel``, ``act``, the solver's warm start, the
  controls, applied forces, mocap poses, ...: everything ``mj_step`` reads), and ``np_random``;
* Atari (ale-py's ``AtariEnv``): the emulator's state with its RNG
  (``cloneState(include_rng=True)``) as ``uint8`` bytes, and ``np_random``;
* MinAtar (``minatar.gym.BaseEnv``): the game's own fields (ints, lists, arrays), the last action
  (sticky actions repeat it) and the ``RandomState`` the game and its sticky actions draw from.

A layer of another class (a gymnasium vector env, a wrapper not listed) leaves the env unsaved:
:func:`env_state` says which layer, and the resumed run starts a new episode.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from typing import Any, cast

import gymnasium as gym
import numpy as np

#: (read the layer's state, put it back)
LayerState = tuple[Callable[[Any], dict[str, Any]], Callable[[Any, dict[str, Any]], None]]
_SCALARS = (type(None), bool, int, float, str, np.generic)


def _fields(*names: str) -> LayerState:
    """A layer whose state is the attributes ``names``, each plain data."""

    def read(layer: Any) -> dict[str, Any]:
        return {name: getattr(layer, name) for name in names}

    def write(layer: Any, state: dict[str, Any]) -> None:
        for name in names:
            setattr(layer, name, state[name])

    return read, write


def _with_np_random(row: LayerState) -> LayerState:
    """``row`` and the state of the layer's ``np_random`` (a numpy ``Generator``: its bit
    generator's state is a dict of ints and a name)."""
    read, write = row

    def read_all(layer: Any) -> dict[str, Any]:
        return {**read(layer), "np_random": layer.np_random.bit_generator.state}

    def write_all(layer: Any, state: dict[str, Any]) -> None:
        write(layer, state)
        layer.np_random.bit_generator.state = state["np_random"]

    return read_all, write_all


def _random_state(random: np.random.RandomState) -> dict[str, Any]:
    """A legacy ``RandomState``'s state (its key as ``int64``: ``uint32`` has no memmap dtype in
    every torch)."""
    name, key, pos, has_gauss, cached = cast(tuple, random.get_state(legacy=True))
    return {"name": name, "key": key.astype(np.int64), "pos": pos, "has_gauss": has_gauss, "cached": cached}


def _set_random_state(random: np.random.RandomState, state: dict[str, Any]) -> None:
    key = np.asarray(state["key"]).astype(np.uint32)
    random.set_state((state["name"], key, state["pos"], state["has_gauss"], state["cached"]))


def _mujoco_module() -> Any:
    import mujoco  # type: ignore[import-untyped]  # (no type information)

    return mujoco


def _mujoco() -> LayerState:
    def read(layer: Any) -> dict[str, Any]:
        mujoco = _mujoco_module()
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        out = np.empty(mujoco.mj_stateSize(layer.model, spec), dtype=np.float64)
        mujoco.mj_getState(layer.model, layer.data, out, spec)
        return {"integration": out}

    def write(layer: Any, state: dict[str, Any]) -> None:
        mujoco = _mujoco_module()
        integration = np.asarray(state["integration"], dtype=np.float64)
        mujoco.mj_setState(layer.model, layer.data, integration, mujoco.mjtState.mjSTATE_INTEGRATION)

    return read, write


def _ale() -> LayerState:
    def read(layer: Any) -> dict[str, Any]:
        blob = layer.ale.cloneState(include_rng=True).serialize()
        return {"emulator": np.frombuffer(blob, dtype=np.uint8).copy()}

    def write(layer: Any, state: dict[str, Any]) -> None:
        import ale_py

        layer.ale.restoreState(ale_py.ALEState(np.asarray(state["emulator"], dtype=np.uint8).tobytes()))

    return read, write


def _minatar() -> LayerState:
    def read(layer: Any) -> dict[str, Any]:
        game = layer.game
        fields = {name: value for name, value in vars(game.env).items() if name != "random"}
        return {"last_action": game.last_action, "random": _random_state(game.random), "game": fields}

    def write(layer: Any, state: dict[str, Any]) -> None:
        game = layer.game
        vars(game.env).update(state["game"])
        game.last_action = state["last_action"]
        _set_random_state(game.random, state["random"])  # in place: the game draws from it too

    return read, write


#: the layer's class (``module.QualName``, it or a base) -> how its state is read and put back
LAYER_STATES: dict[str, LayerState] = {
    "gymnasium.wrappers.common.TimeLimit": _fields("_elapsed_steps"),
    "gymnasium.wrappers.common.OrderEnforcing": _fields("_has_reset"),
    "gymnasium.envs.classic_control.cartpole.CartPoleEnv": _with_np_random(
        _fields("state", "steps_beyond_terminated")
    ),
    "gymnasium.envs.classic_control.acrobot.AcrobotEnv": _with_np_random(_fields("state")),
    "gymnasium.envs.classic_control.mountain_car.MountainCarEnv": _with_np_random(_fields("state")),
    "torchrl_impper.envs.cliffwalk.BlindCliffwalkEnv": _with_np_random(_fields("state")),
    "gymnasium.envs.mujoco.mujoco_env.MujocoEnv": _with_np_random(_mujoco()),
    "ale_py.env.AtariEnv": _with_np_random(_ale()),
    "minatar.gym.BaseEnv": _minatar(),
}


def is_data(value: Any) -> bool:
    """Whether ``value`` is plain data: ``None``, a bool, number or string, a numpy array of
    numbers, or a list, tuple or string-keyed dict of plain data."""
    if isinstance(value, _SCALARS):
        return True
    if isinstance(value, np.ndarray):
        return not value.dtype.hasobject
    if isinstance(value, list | tuple):
        return all(is_data(item) for item in value)
    if isinstance(value, dict):
        return all(isinstance(key, str) and is_data(item) for key, item in value.items())
    return False


def _layers(env: gym.Env) -> Iterator[Any]:
    layer: Any = env
    while True:
        yield layer
        if not isinstance(layer, gym.Wrapper):
            return
        layer = layer.env


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _row(layer: Any) -> LayerState | None:
    return next((LAYER_STATES[_name(c)] for c in type(layer).__mro__ if _name(c) in LAYER_STATES), None)


def env_state(env: gym.Env) -> tuple[list[dict[str, Any]] | None, str | None]:
    """``(state, None)``: each layer's class name and state, outermost first; or ``(None,
    reason)`` where a layer has no row in :data:`LAYER_STATES` or holds more than plain data."""
    state = []
    for layer in _layers(env):
        row = _row(layer)
        if row is None:
            return None, f"{_name(type(layer))} has no data state (envs/state.py:LAYER_STATES)"
        fields = row[0](layer)
        if not is_data(fields):
            return None, f"the state of {_name(type(layer))} is not plain data"
        state.append({"layer": _name(type(layer)), **copy.deepcopy(fields)})  # a snapshot, not views
    return state, None


def load_env_state(env: gym.Env, state: list[dict[str, Any]]) -> None:
    """Puts back what :func:`env_state` returned, into ``env`` built from the same config. Raises
    ``ValueError`` naming both when the saved layers are not ``env``'s."""
    layers = list(_layers(env))
    saved = [layer["layer"] for layer in state]
    if saved != [_name(type(layer)) for layer in layers]:
        raise ValueError(
            f"the checkpoint's environment is {saved}, this run's is "
            f"{[_name(type(layer)) for layer in layers]}: resume with the config that wrote it"
        )
    for layer, fields in zip(layers, state, strict=True):
        row = _row(layer)
        assert row is not None  # the names match the layers env_state saved, each with a row
        row[1](layer, copy.deepcopy({key: value for key, value in fields.items() if key != "layer"}))
