"""Counts with their nouns (hddpg/text.py): `hddpg up` used to say "1 simulators"."""

from hddpg.text import plural


def test_one_is_singular_and_every_other_count_plural():
    assert plural(1, "simulator") == "1 simulator"
    assert [plural(n, "episode") for n in (0, 2, 20000)] == ["0 episodes", "2 episodes",
                                                            "20000 episodes"]  # fmt: skip
    assert plural(3, "batch", "batches") == "3 batches"
