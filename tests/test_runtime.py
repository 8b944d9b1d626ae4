import threading
import time
from types import SimpleNamespace

import numpy as np

from emp_core.adapt.runtime import AdaptiveServer
from emp_ros.testing import wait_until


class FakeAdapter:
    """Adapter double: the x of the 'box' pose gives the 'policy' ("policy", x).

    x >= 0: certified (report.ok); x < 0: an uncertified policy object (report.ok False,
    the way an adapter hands back what failed its certificate); x = +inf: a result
    without a policy; NaN: raises.
    """

    def __init__(self, delay=0.02):
        self.delay = delay
        self.calls = []
        self.entered = threading.Event()  # set when adapt() is called
        self.gate = threading.Event()  # adapt() waits for it
        self.gate.set()

    def adapt(self, object_poses, robot_pose=None):
        self.entered.set()
        self.gate.wait()
        x = float(object_poses["box"][0])
        self.calls.append(x)
        time.sleep(self.delay)
        if np.isnan(x):
            raise ValueError("NaN pose")
        if np.isinf(x):
            return SimpleNamespace(policy=None, report=None)
        ok = x >= 0
        return SimpleNamespace(
            policy=("policy", x), report=SimpleNamespace(ok=ok, reason="" if ok else "negative x")
        )


def pose(x):
    return np.array([x, 0, 0, 0, 0, 0, 1.0])


def test_swap_coalesce_and_fallback():
    ad = FakeAdapter()
    swaps = []
    srv = AdaptiveServer(ad, ("policy", "nominal"), on_swap=lambda p, r: swaps.append(p))
    try:
        assert srv.policy == ("policy", "nominal")
        ad.gate.clear()
        ad.entered.clear()
        srv.submit({"box": pose(1.0)})
        assert ad.entered.wait(5.0)  # the worker is now blocked inside adapt(1.0)
        for x in (2.0, 3.0, 4.0):
            srv.submit({"box": pose(x)})
        ad.gate.set()
        assert srv.wait_idle(5.0)
        assert ad.calls == [1.0, 4.0]  # 2.0 and 3.0 coalesced away
        assert srv.policy == ("policy", 4.0)
        st = srv.stats()
        assert st.version == 2 and st.coalesced == 2 and st.failures == 0
        assert swaps == [("policy", 1.0), ("policy", 4.0)]
    finally:
        srv.close()


def test_uncertified_empty_and_failed_adaptations_are_never_served():
    ad = FakeAdapter(delay=0.0)
    swaps = []
    srv = AdaptiveServer(ad, ("policy", "nominal"), on_swap=lambda p, r: swaps.append(p))
    try:
        srv.submit({"box": pose(4.0)})
        assert srv.wait_idle(5.0)
        assert srv.policy == ("policy", 4.0)
        # an uncertified policy object (report.ok False): not served, the reason recorded
        srv.submit({"box": pose(-1.0)})
        assert srv.wait_idle(5.0)
        assert ad.calls[-1] == -1.0
        st = srv.stats()
        assert srv.policy == ("policy", 4.0)
        assert st.failures == 1 and st.version == 1 and st.last_error == "negative x"
        assert srv.last_result.policy == ("policy", -1.0)  # it was offered, and refused
        # a result without a policy
        srv.submit({"box": pose(np.inf)})
        assert srv.wait_idle(5.0)
        st = srv.stats()
        assert srv.policy == ("policy", 4.0)
        assert st.failures == 2 and st.last_error == "adaptation returned no policy"
        # an exception in the adapter
        srv.submit({"box": pose(np.nan)})
        assert srv.wait_idle(5.0)
        st = srv.stats()
        assert srv.policy == ("policy", 4.0)
        assert st.failures == 3 and st.last_error == "ValueError: NaN pose"
        assert st.version == 1 and st.adaptations == 1
        # on_swap ran for the one certified swap only
        assert swaps == [("policy", 4.0)]
        # and the worker is still alive: the next certified result is served
        srv.submit({"box": pose(5.0)})
        assert srv.wait_idle(5.0)
        assert srv.policy == ("policy", 5.0) and srv.stats().version == 2
    finally:
        srv.close()


def test_rate_is_swaps_per_second_over_the_window():
    ad = FakeAdapter(delay=0.0)
    window = 0.5
    srv = AdaptiveServer(ad, "p0", window_s=window)
    try:
        n, gap = 10, 0.01
        t0 = time.monotonic()
        for i in range(n):
            srv.submit({"box": pose(float(i))})
            assert srv.wait_idle(5.0)
            time.sleep(gap)  # spaces the swaps (the quantity measured), not a wait
        rate = srv.stats().rate_hz
        t1 = time.monotonic()
        assert srv.stats().adaptations == n
        if t1 - t0 < window:  # all n swaps inside the window (a loaded machine may be slower)
            # n swaps between t0 and t1, at least (n - 1) gaps apart: rate in between
            assert n / (t1 - t0) <= rate <= n / ((n - 1) * gap)
        # once the window has passed without swaps, the rate is zero
        assert wait_until(lambda: srv.stats().rate_hz == 0.0, timeout=5.0)
    finally:
        srv.close()
