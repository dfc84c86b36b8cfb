"""Objects shared between threads: calls serialise, nothing crashes, results stay valid."""

import threading

import numpy as np

import cuniform


def test_one_controller_many_threads(ctl):
    errors, results = [], []

    def work(i):
        try:
            for k in range(10):
                if k % 3 == 0:
                    ctl.set_goal((5.0, 0.1 * i, 0.0))
                u = ctl.command(np.array([0.0, 0.0, 0.0]))
                results.append(u)
                ctl.optimal_trajectory()
                ctl.candidates()
                ctl.status
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(results) == 40 and all(r.shape == (1,) and np.isfinite(r).all() for r in results)


def test_separate_controllers_in_threads_share_a_bank(car, bank):
    out = {}

    def work(i):
        c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=200, cu_samples=200, seed=i)
        ep = cuniform.simulate(c, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), [[2.0, 0.3, 0.3]], time_limit=15.0)
        out[i] = ep["outcome"]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out == {0: "success", 1: "success", 2: "success"}


def test_gil_is_released_during_command(car, bank):
    # One long call (a whole simulated episode) in a thread: if it held the GIL, this thread
    # could not count meanwhile.
    c = cuniform.Controller("cu_mppi", vehicle=car, bank=bank, samples=1000, cu_samples=1000)
    done = threading.Event()

    def run():
        cuniform.simulate(c, (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), time_limit=15.0)
        done.set()

    t = threading.Thread(target=run)
    t.start()
    spins = 0
    while not done.is_set():
        spins += 1
    t.join()
    assert spins > 1000
