"""Ankle dynamics, damper, servo, gait input and the Gymnasium environment.

Importing this package registers `SemiActiveAnkle-v0` with Gymnasium.
"""

import gymnasium

gymnasium.register(id="SemiActiveAnkle-v0", entry_point="envs.ankle_env:SemiActiveAnkleEnv")
