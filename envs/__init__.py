"""Ankle dynamics, damper, servo, gait input and the Gymnasium environments.

Importing this package registers `SemiActiveAnkle-v0` (the default configuration, forces
sensed with Gaussian error), `SemiActiveAnkleMagnetometer-v0` (forces through the
magnetometer simulator and force MLP) and `SemiActiveAnkleRandomised-v0` (the training
distribution: configs/paper.yaml under the `randomised` scenario set), each with its batched
form for `gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`. All take
`config=`, `overrides=`, `scenario=` and `render_mode="rgb_array"` (envs/ankle_env.py).

Where gymnasium is not installed (the prototype's host, which runs the numpy policy and the
sensing stack: docs/architecture.md), the package imports without registering anything.
"""

try:
    import gymnasium
except ModuleNotFoundError:  # a deploy-only host: nothing to register with
    gymnasium = None

if gymnasium is not None:
    gymnasium.register(
        id="SemiActiveAnkle-v0",
        entry_point="envs.ankle_env:SemiActiveAnkleEnv",
        vector_entry_point="envs.vector_env:AnkleVectorEnv",
    )
    gymnasium.register(
        id="SemiActiveAnkleMagnetometer-v0",
        entry_point="envs.ankle_env:SemiActiveAnkleEnv",
        vector_entry_point="envs.vector_env:AnkleVectorEnv",
        kwargs={"force_sensing": "magnetometer"},
    )
    gymnasium.register(
        id="SemiActiveAnkleRandomised-v0",
        entry_point="envs.ankle_env:SemiActiveAnkleEnv",
        vector_entry_point="envs.vector_env:AnkleVectorEnv",
        kwargs={"config": "paper", "scenario": "randomised"},
    )
