"""The base of every error the generator raises for input it cannot use (a file, folder, option, setting).

Each module subclasses it (BVHError, AudioError, TrainError, ...) with a message naming the file, field and
numbers; the command line (generator/cli.py) prints such an error as `error: MESSAGE` and exits with 1.
"""

from __future__ import annotations


class InputError(ValueError):
    """A file, folder, option or configuration the generator cannot use; the message says which and why."""
