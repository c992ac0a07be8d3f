"""hddpg: the front door of the project (CLI, errors, config loading, logging) and the
ground floor (``transitions``: the columns protocol/ and agents/ both hold).

The science lives in ``agents/``, the wire contract in ``protocol/``, and the running
services in ``services/``; this package only holds what every one of them shares.
"""

__version__ = "0.1.0"
