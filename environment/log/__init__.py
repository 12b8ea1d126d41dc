"""The MCAP log contract: record bodies shared by simulator and hub (records), the recorder
and its appender, the digest that seals a log, and a run's segment files.

Imports mcap, orjson and the standard library only: no bus, no model.
"""

__all__ = ["digest", "mcap_append", "recorder", "records", "segments"]
