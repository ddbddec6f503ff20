"""The prototype's side of the testbed: serial protocols, links, the event-driven deployment loop
with its safety layer, the emulator of the whole prototype, and reference firmware.

`hardware/` may import `sensing/`, `envs/` and `agents/`; nothing imports `hardware/`. The
`ankle` entry point is `hardware.cli:main`, which extends agents' command line.
"""
