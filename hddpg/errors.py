"""Typed errors shared by every package. Libraries raise these; only the CLI turns
them into a one-line message and an exit code (see ``hddpg.entry.run_entry``)."""


class HddpgError(Exception):
    """Base of every error the project raises on purpose."""


class ConfigError(HddpgError, ValueError):
    """A config file, experiment file or CLI value is wrong.

    The message names the offending key (``section.key``) and says what was expected
    and what arrived, so one line is enough to fix it.
    """
