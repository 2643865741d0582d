"""The controller's view of its peers' liveliness tokens (no Zenoh, no clock; thread-safe).

Zenoh reports a token's loss now and then under the wrong key (as this process's own):
the shell then asks who is there. The answer takes up to a second; news heard meanwhile
wins over it, so that a killed DAQ whose successor announced itself while the check ran is
not declared lost by the check's late answer (the chaos suite: the next run was refused,
the outputs held at SAFEOP waiting for a DAQ that was there).
"""

from __future__ import annotations

import threading
from collections.abc import Collection

PEERS = ("plant", "daq")


class PeerPresence:
    """Per peer: token present, and how many times its token changed (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = dict.fromkeys(PEERS, (False, 0))

    def heard(self, service: str, present: bool) -> None:
        """A token of `service` was declared (present) or undeclared."""
        with self._lock:
            self._state[service] = (present, self._state[service][1] + 1)

    def ask(self) -> dict[str, tuple[bool, int]]:
        """The state when a check begins, for `answer`."""
        with self._lock:
            return dict(self._state)

    def answer(self, asked: dict[str, tuple[bool, int]], alive: Collection[str]) -> list[str]:
        """The peers the check finds lost: present when it was asked, absent from its
        answer, and nothing heard of them since; they are taken as lost from now on."""
        lost = []
        with self._lock:
            for service in PEERS:
                if service not in alive and asked[service][0] \
                        and self._state[service] == asked[service]:
                    self._state[service] = (False, asked[service][1] + 1)
                    lost.append(service)
        return lost
