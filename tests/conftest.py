"""Test-suite set-up shared by every test package."""

from __future__ import annotations

import signal

# A shell without job control starts background commands (`make test &`, `nohup ... &`)
# with SIGINT ignored, and a process started with SIGINT ignored keeps ignoring it, as do
# its children: the Ctrl-C tests (they send SIGINT to a CLI subprocess) would then watch
# the command run to the end. Restoring Python's handler here makes the children start with
# the default disposition (exec resets handled signals), however the suite was started.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
