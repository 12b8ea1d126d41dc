"""The MCAP log contract: record bodies shared by simulator and hub (records), the recorder
and its appender, the hub's writer process (offload), the digest that seals a log, and a
run's segment files.

Imports mcap, orjson, msgpack, numpy (records) and the standard library only: no bus, no
model.
"""

__all__ = ["digest", "mcap_append", "offload", "recorder", "records", "segments"]
