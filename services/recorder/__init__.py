"""The recorder service (every published sample and exchange into MCAP) and replay.

- :mod:`.service`: :class:`~.service.Recorder`, the Zenoh service;
- :mod:`.sink`: the queue and writer thread behind it;
- :mod:`.topics`: which schema each key expression is recorded with;
- :mod:`.replay`: re-send recorded requests, compare the replies.
"""
