"""Ankle dynamics, damper, servo, gait input and the Gymnasium environments.

Importing this package registers `SemiActiveAnkle-v0` (forces sensed with Gaussian error) and
`SemiActiveAnkleMagnetometer-v0` (forces through the magnetometer simulator and force MLP),
and their batched form for `gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`.
"""

import gymnasium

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
