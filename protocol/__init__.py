"""hddpg's wire protocol over Zenoh, version 1 — the spec is ``protocol/PROTOCOL.md``.

Where things are:

- ``protocol.keys`` — ``Keys(run_id)``: every key expression of a run; ``parse_key``.
- ``protocol.messages`` — ``ExperienceBatch``, ``Weights``, ``LearnerStatus``,
  ``ExplorationControl``, ``EvalResult``, ``Metrics``: their fields and ``check``.
- ``protocol.codec`` — the one place that knows the bytes (msgpack for bulk streams,
  JSON for the rest): ``encode(msg, limits)``, ``decode(Type, data, limits)``,
  ``decode_any``, the Zenoh encoding strings.
- ``protocol.streams`` — each stream's QoS, ``declare_publisher``, ``decode_sample``,
  ``LatchedPublisher`` / ``get_latest`` for the ``.../latest`` queryables,
  ``declare_alive``, ``has_subscribers``.
- ``protocol.session`` — ``SessionConfig``, CLI/environment options, ``open_session``.
- ``protocol.recorder`` / ``protocol.reassembly`` — env steps to batches (frame ids,
  stacks, episodes) and back to transitions with stacked images; ``FrameStore``,
  ``SequenceTracker`` (lost and repeated batches per simulator incarnation).
- ``protocol.tap`` — ``Tap``: samples of a key expression queued for the caller's
  thread; ``LatestMetrics``: the newest Metrics of each service instance.
- ``protocol.backpressure`` — ``CreditGate``: a simulator's share of the learner's credit.
- ``protocol.limits`` — ``Limits``: the size bounds every decoder applies.
- ``protocol.errors`` — ``ProtocolError`` (names the field), ``SessionError``.
- Tools: ``protocol.show``, ``protocol.check``, ``protocol.router`` (``hddpg protocol ...``).

Typed strictly (``make lint`` runs ``mypy --strict`` on it).

No torch and no pybullet here: simulators, dashboards and tests use it on their own.
"""
