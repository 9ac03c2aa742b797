"""``wingbo.parallel.pool.run_bounded``: the one bounded Ray task pool.

The scheduling rules (never more than W in flight, items consumed lazily and in order,
cancellation of what is in flight on an early stop) are checked on a scripted stand-in for
the ``ray`` module, which completes tasks in an order the test chooses; the same calls then
run on a small local Ray cluster (2 CPUs) where Ray imports (skipped with the reason
otherwise): results, a task's own exception handed to ``on_error``, ``TaskError``.
"""

from __future__ import annotations

import pytest

from wingbo.errors import EvaluationError
from wingbo.parallel.pool import TaskError, cluster_cpus, describe_error, run_bounded


# ----------------------------------------------------------------------------- a scripted ray
class _RayError(Exception):
    pass


class _TaskFailed(_RayError):
    def __init__(self, cause: BaseException) -> None:
        super().__init__(str(cause))
        self.cause = cause


class _Ref:
    def __init__(self, fn, args) -> None:
        self.fn, self.args = fn, args


class FakeRay:
    """Enough of ``ray`` for ``run_bounded``: tasks run when fetched; ``wait`` returns the
    pending task that ``pick`` chooses (default: the newest, so completions come out of order)."""

    class exceptions:
        RayError = _RayError

    def __init__(self, pick=lambda refs: refs[-1]) -> None:
        self.pick = pick
        self.submitted: list[tuple] = []
        self.cancelled: list[tuple] = []
        self.options_seen: dict = {}
        self.in_flight = 0
        self.max_in_flight_seen = 0

    def remote(self, fn):
        fake = self

        class Remote:
            def options(self, **kw):
                fake.options_seen = kw
                return self

            def remote(self, *args):
                fake.submitted.append(args)
                fake.in_flight += 1
                fake.max_in_flight_seen = max(fake.max_in_flight_seen, fake.in_flight)
                return _Ref(fn, args)

        return Remote()

    def wait(self, refs, num_returns=1):
        ref = self.pick(refs)
        return [ref], [r for r in refs if r is not ref]

    def get(self, ref):
        self.in_flight -= 1
        try:
            return ref.fn(*ref.args)
        except Exception as exc:  # what Ray does: the task's exception, wrapped
            raise _TaskFailed(exc) from None

    def cancel(self, ref, force=False):
        self.cancelled.append((ref.args, force))
        self.in_flight -= 1

    def cluster_resources(self):
        return {"CPU": 3.0}


def _square(x):
    return x * x


def _fail_on_3(x):
    if x == 3:
        raise ValueError(f"bad item {x}\nsecond line")
    return x


def test_bounded_lazy_and_complete():
    ray = FakeRay()
    consumed = []

    def items():
        for i in range(10):
            consumed.append(i)
            yield i

    results = {}
    handled = run_bounded(ray, _square, items(), 3, lambda item, v: results.__setitem__(item, v),
                          options={"num_cpus": 1})
    assert handled == 10 and results == {i: i * i for i in range(10)}
    assert ray.max_in_flight_seen == 3 and ray.in_flight == 0 and not ray.cancelled
    assert [a for (a,) in ray.submitted] == list(range(10))  # submitted in order
    assert ray.options_seen == {"num_cpus": 1} and cluster_cpus(ray) == 3


def test_args_and_on_error_that_goes_on():
    ray = FakeRay(pick=lambda refs: refs[0])
    seen, errors = [], []
    handled = run_bounded(ray, lambda shared, x: shared + _fail_on_3(x), range(5), 2,
                          lambda item, v: seen.append((item, v)),
                          lambda item, exc: errors.append((item, type(exc), describe_error(exc))),
                          args=lambda x: (100, x))
    assert handled == 5 and seen == [(0, 100), (1, 101), (2, 102), (4, 104)]
    assert errors == [(3, ValueError, "ValueError: bad item 3")]  # the task's own exception, first line


@pytest.mark.parametrize("stop", ["on_result", "on_error", "default", "interrupt"])
def test_an_early_stop_cancels_what_is_in_flight(stop):
    ray = FakeRay(pick=lambda refs: refs[0])  # completions in order: item k finishes k-th
    consumed = []

    def items():
        for i in range(100):
            consumed.append(i)
            yield i

    class Stop(Exception):
        pass

    def on_result(item, value):
        if stop == "on_result" and item == 3:
            raise Stop
        if stop == "interrupt" and item == 3:
            raise KeyboardInterrupt

    def on_error(item, exc):
        raise Stop

    expected = {"on_result": Stop, "on_error": Stop, "default": TaskError, "interrupt": KeyboardInterrupt}[stop]
    with pytest.raises(expected) as info:
        run_bounded(ray, _fail_on_3 if stop in ("on_error", "default") else _square, items(), 4, on_result,
                    on_error if stop == "on_error" else None, force_cancel=True)
    # items 0..3 were handled; 4, 5, 6 were in flight and are cancelled; nothing more was taken
    assert consumed == list(range(7))
    assert ray.cancelled == [((4,), True), ((5,), True), ((6,), True)] and ray.in_flight == 0
    if stop == "default":
        assert isinstance(info.value, EvaluationError) and info.value.item == 3
        assert isinstance(info.value.error, ValueError)
        assert str(info.value) == "the task for 3 failed on the Ray cluster: ValueError: bad item 3"


def test_nothing_to_do_and_bad_bounds():
    ray = FakeRay()
    assert run_bounded(ray, _square, [], 2, lambda *a: None) == 0 and not ray.submitted
    for bad in (0, -1, 1.5, True, None):
        with pytest.raises(ValueError, match="max_in_flight"):
            run_bounded(ray, _square, [1], bad, lambda *a: None)


# ----------------------------------------------------------------------------- a real local cluster
@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="Ray is not installed here (pip install 'wingbo[ray]'); "
                                            "the pool's cluster tests need it")
    if ray.is_initialized():  # pragma: no cover - another module's cluster
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.ray
def test_on_a_local_cluster(ray_cluster):
    ray = ray_cluster
    results = {}
    assert run_bounded(ray, _square, range(12), 2, lambda item, v: results.__setitem__(item, v),
                       options={"num_cpus": 1, "max_retries": 0}) == 12
    assert results == {i: i * i for i in range(12)} and cluster_cpus(ray) == 2

    seen, errors = [], []
    run_bounded(ray, _fail_on_3, range(6), 2, lambda item, v: seen.append(item),
                lambda item, exc: errors.append((item, exc)), options={"num_cpus": 1, "max_retries": 0})
    assert sorted(seen) == [0, 1, 2, 4, 5]
    ((item, exc),) = errors
    assert item == 3 and isinstance(exc, ValueError) and describe_error(exc) == "ValueError: bad item 3"

    with pytest.raises(TaskError, match=r"the task for 3 failed on the Ray cluster: ValueError: bad item 3"):
        run_bounded(ray, _fail_on_3, range(6), 1, lambda item, v: None, options={"num_cpus": 1, "max_retries": 0})
