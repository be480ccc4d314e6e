"""The Hydra-configured off-policy trainers behind ``impper-train``: :mod:`.build` makes a run's
parts from the config, :mod:`.run` runs them, and :mod:`.dqn`, :mod:`.ddpg`, :mod:`.td3` and
:mod:`.sac` supply each algorithm's networks, loss and exploration; :mod:`.config` is the schema."""
