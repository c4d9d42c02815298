"""One arm over the network: the share server (``umirobot-edu share``), its guard, token and round trip.

:mod:`.server` serves an arm to one RFC 2217 client at a time, behind :mod:`.guard`
(the port the client sees, the commands that pass) and :mod:`.token`; the
RFC 2217 bytes are filtered by :mod:`.rfc2217_filter`; :mod:`.round_trip`
measures the network delay the operator feels; :mod:`.cli` is the ``share`` command.

Nothing is imported here, so importing one module of the family costs only that module.
"""
