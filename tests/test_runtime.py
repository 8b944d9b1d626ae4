import threading
import time
from types import SimpleNamespace

import numpy as np

from emp_core.runtime import AdaptiveServer


class FakeAdapter:
    """Adapter double: returns the x of the 'box' pose as 'policy'; fails on negative x."""

    def __init__(self, delay=0.02):
        self.delay = delay
        self.calls = []
        self.gate = threading.Event()
        self.gate.set()

    def adapt(self, object_poses, robot_pose=None):
        self.gate.wait()
        x = float(object_poses["box"][0])
        self.calls.append(x)
        time.sleep(self.delay)
        if np.isnan(x):
            raise ValueError("NaN pose")
        ok = x >= 0
        return SimpleNamespace(policy=("policy", x) if ok else None,
                               report=SimpleNamespace(ok=ok, reason="" if ok else "negative x"))


def pose(x):
    return np.array([x, 0, 0, 0, 0, 0, 1.0])


def test_swap_coalesce_and_fallback():
    ad = FakeAdapter()
    srv = AdaptiveServer(ad, ("policy", "nominal"))
    try:
        assert srv.policy == ("policy", "nominal")
        ad.gate.clear()
        srv.submit({"box": pose(1.0)})
        time.sleep(0.05)  # the worker is now blocked inside adapt(1.0)
        for x in (2.0, 3.0, 4.0):
            srv.submit({"box": pose(x)})
        ad.gate.set()
        assert srv.wait_idle(5.0)
        assert ad.calls == [1.0, 4.0]  # 2.0 and 3.0 coalesced away
        assert srv.policy == ("policy", 4.0)
        st = srv.stats()
        assert st.version == 2 and st.coalesced == 2 and st.failures == 0
        srv.submit({"box": pose(-1.0)})  # uncertified -> keep last valid
        assert srv.wait_idle(5.0)
        srv.submit({"box": pose(np.nan)})  # exception -> keep last valid
        assert srv.wait_idle(5.0)
        st = srv.stats()
        assert srv.policy == ("policy", 4.0)
        assert st.failures == 2 and "NaN pose" in st.last_error
    finally:
        srv.close()


def test_rate_measured():
    ad = FakeAdapter(delay=0.0)
    srv = AdaptiveServer(ad, "p0", window_s=1.0)
    try:
        for i in range(20):
            srv.submit({"box": pose(float(i))})
            srv.wait_idle(1.0)
            time.sleep(0.01)
        assert srv.stats().rate_hz > 20.0
    finally:
        srv.close()
