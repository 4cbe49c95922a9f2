"""Scenes and what is done with them: validate, run, unload, calibrate; `commands.py` is what
the `cornea` command line calls."""
