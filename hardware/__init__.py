"""The prototype's side of the testbed: serial protocols, links, the event-driven deployment loop
with its safety layer, the emulator of the whole prototype, and reference firmware.

`hardware/` may import `sensing/`, `envs/` and `agents/`; only
the `ankle` command line (ankle/) imports it.
"""
