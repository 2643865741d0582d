"""`microvib-daq`: the signal acquisition process.

Exit codes: 0 after SIGTERM/SIGINT (recording closed cleanly), 2 bad settings, 3 the plant
never described itself, 4 the plant's channels cannot resolve six DOF (or its channel table
is invalid), 5 the router cannot be reached, 6 closing the recording hung after SIGTERM.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import signal
import sys
import threading
import time

from microvib.proto.arguments import add_link_args, link_overrides
from microvib.proto.settings import SettingsError, load_settings

log = logging.getLogger("microvib.daq")


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="microvib-daq", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="settings TOML (env MICROVIB_DAQ_CONFIG)")
    add_link_args(p)
    p.add_argument("--recordings-dir", help="where run files go (default ./runs)")
    p.add_argument("--log-level", default="INFO")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    logging.basicConfig(level=args.log_level,
                        format="%(asctime)s daq %(levelname)s %(message)s")
    from microvib.daq.shell.settings import DaqSettings

    link = link_overrides(args)
    try:
        settings = load_settings(DaqSettings, args.config or os.environ.get("MICROVIB_DAQ_CONFIG"),
                                 "MICROVIB_DAQ_",
                                 overrides={"recordings_dir": args.recordings_dir, "link": link})
    except SettingsError as exc:
        print(f"microvib-daq: {exc}", file=sys.stderr)
        return 2
    return serve(settings)


def serve(settings) -> int:  # DaqSettings, imported lazily
    """Run the DAQ until SIGTERM or SIGINT."""
    from microvib.daq.core.channels import ChannelTableError
    from microvib.daq.core.pipeline import warm_up
    from microvib.daq.core.reduction import SpanError
    from microvib.daq.shell.service import DaqService, SensorHandoff
    from microvib.proto import realtime as rt
    from microvib.proto.transport import Link, fetch_plant_info_from

    warm_up()  # compiled at normal priority (pipeline.warm_up says why)
    realtime = rt.wanted(settings.realtime, realtime_run=False)
    if realtime:  # before the session's threads
        log.info("%s", rt.apply(settings.realtime, "daq").summary())
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        link = Link(settings.link, "daq", announce=False)
    except Exception as exc:  # zenoh raises its own error type when no router answers
        log.error("cannot open the zenoh session (%s): %s", settings.link.connect, exc)
        return 5
    with link:
        # Subscribed before present: the controller brings its I/O up when it sees us.
        handoff = SensorHandoff(link)
        link.announce()
        try:
            info, plant_session = fetch_plant_info_from(link, settings.plant_info_timeout_s,
                                                        stop)
        except TimeoutError as exc:
            log.error("%s", exc)
            return 0 if stop.is_set() else 3
        try:
            service = DaqService(link, settings, info, plant_session)
        except (SpanError, ChannelTableError) as exc:
            log.error("plant %s refused: %s", info.rig, exc)
            return 4
        # Collected before the sensor path connects: a full pass here (tens of ms, the
        # GIL held) once ran while the controller's first run was already starting and
        # stalled accel6 past its 100 ms watchdog 0.2 s into a realtime run.
        gc.collect()
        gc.freeze()  # start-up objects leave the collector's view: shorter GC pauses
        if realtime:
            gc.disable()  # collected between recordings instead (below): no pass mid-run
        service.start(handoff)
        recording_was = False
        log.info("daq ready: %d channels, cond %.3g, recordings in %s",
                 service.table.n_channels, service.pipe.reduction.cond,
                 settings.recordings_dir)
        period = min(1.0 / settings.ui_rate_hz, settings.recording.flush_interval_s)
        next_t = time.monotonic()
        try:
            while not stop.is_set():
                try:
                    service.tick()
                except Exception:  # a failed UI update must not end the acquisition
                    log.exception("periodic update failed")
                recording = service.recording.rec is not None
                if realtime and recording_was and not recording:
                    gc.collect()
                recording_was = recording
                next_t = max(next_t + period, time.monotonic())
                stop.wait(max(0.0, next_t - time.monotonic()))
        finally:
            # A stuck close (an HDF5 call that never returns) must not keep the process
            # alive after SIGTERM: the file is readable up to its last flush anyway.
            guard = threading.Timer(CLOSE_TIMEOUT_S, _close_timed_out)
            guard.daemon = True
            guard.start()
            service.close("terminated", "DAQ stopped (signal)")
            guard.cancel()
        log.info("daq stopped")
    return 0


CLOSE_TIMEOUT_S = 8.0


def _close_timed_out() -> None:
    log.error("closing the recording took over %.0f s: exiting without it", CLOSE_TIMEOUT_S)
    logging.shutdown()
    os._exit(6)


if __name__ == "__main__":
    sys.exit(main())
