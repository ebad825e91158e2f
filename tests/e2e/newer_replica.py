"""The server as its next version would be if it changed the session state's format: it writes
``vlv-session/2`` and still reads ``vlv-session/1``. ``python -m tests.e2e.newer_replica`` takes
the server's arguments; the rolling-upgrade test runs it beside today's server on one Redis.
(Version 2 here is version 1 under a new name: what matters is which versions each reads.)
"""

from __future__ import annotations

from service.policy import state_format

state_format.STATE_FORMAT = "vlv-session/2"
state_format.READABLE_FORMATS = frozenset({"vlv-session/1", "vlv-session/2"})

if __name__ == "__main__":
    from service.__main__ import main

    main()
