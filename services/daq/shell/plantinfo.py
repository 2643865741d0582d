"""Asking the plant (simulated or hardware) for its description, until it answers."""

from __future__ import annotations

import logging
import threading
import time

from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.transport import Link, query

log = logging.getLogger("microvib.daq")


def fetch_plant_info(link: Link, timeout_s: float, stop: threading.Event | None = None,
                     retry_s: float = 0.25) -> m.PlantInfo:
    """Query plant/info until a valid PlantInfo arrives; TimeoutError after timeout_s.

    Invalid replies are counted under the key like any other bad payload.
    """
    key = link.keys.plant_info
    codec = Codec(m.PlantInfo)
    deadline = time.monotonic() + timeout_s
    attempts = 0
    last = "no reply"
    while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
        attempts += 1
        try:
            remaining = max(0.1, min(2.0, deadline - time.monotonic()))
            info: m.PlantInfo = codec.decode(query(link.session, key, b"", remaining))
            if info.tick_rate_hz != m.TICK_RATE_HZ:
                raise ProtoError(f"tick_rate_hz {info.tick_rate_hz}, this build runs at "
                                 f"{m.TICK_RATE_HZ}")
            return info
        except ProtoError as exc:
            link.count_error(key, exc)
            last = f"invalid reply: {exc}"
        except (TimeoutError, ConnectionError) as exc:
            last = str(exc)
        if attempts == 1 or attempts % 20 == 0:
            log.info("waiting for the plant on %s (%s)", key, last)
        if stop is not None:
            stop.wait(retry_s)
        else:
            time.sleep(retry_s)
    raise TimeoutError(f"{key}: no valid plant description within {timeout_s:g} s ({last})")
