"""The stop path's CPU priority: the event loop ``POST /stop`` is answered on and the threads
that halt the arm run at a raised priority where the system allows it.

On a cell's computer the service shares the cores with the robot's own control process, the
cameras' drivers and, on the simulated cell, the physics and the renderer. When every core is
busy, a thread that wakes for a stop waits for one (10–13 ms at p99 on the 2-core VM, measured
by ``pickpoint bench stop``'s no-op probe). A raised priority lets it take a core at once.

Raising a priority needs ``CAP_SYS_NICE`` (root, or an ``rtprio``/``nice`` limit in
``/etc/security/limits.conf``, the set-up libfranka asks for its own real-time thread). Without
it nothing changes and the service says so once. Only the calling thread is raised, with
``SCHED_RESET_ON_FORK``: the threads and processes it starts afterwards (the request thread
pool, the perception loop, the rig) run at the ordinary priority, so that the raised ones are
those that only ever do short work.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

STOP_NICE = -5  # the stop path's niceness (the ordinary one is 0; -20 is the highest)

_refused = threading.Event()  # the system said no once: say it once, then stop asking


def raise_this_thread(nice: int = STOP_NICE, *, what: str) -> bool:
    """Give the calling thread niceness ``nice`` (only it: threads and processes it starts
    later get the ordinary priority). Returns whether the system allowed it; a refusal is
    logged once (the service runs on, at the ordinary priority)."""
    if not hasattr(os, "SCHED_RESET_ON_FORK") or _refused.is_set():
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER | os.SCHED_RESET_ON_FORK, os.sched_param(0))
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except PermissionError:
        _refused.set()
        log.info(
            "the stop path runs at the ordinary CPU priority: raising %s's needs CAP_SYS_NICE "
            "(root, or a 'nice' limit in /etc/security/limits.conf)",
            what,
        )
        return False
    log.debug("%s runs at niceness %d", what, nice)
    return True
