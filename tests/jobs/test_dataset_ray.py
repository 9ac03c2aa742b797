"""The dataset job on Ray: a local cluster with 2 CPUs gives the same dataset, row for row and
bit for bit, as the local backend, with 1 and 2 workers, and resumes across backends.

Skipped (with the reason) only where Ray cannot be imported; CI installs ``wingbo[ray]``.
"""

from __future__ import annotations

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed here (pip install 'wingbo[ray]'); "
                                        "the Ray backend tests need it")

from wingbo.jobs.dataset import DatasetConfig, make_dataset, read_card, read_dataset  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.slow]

# 5 chunks (64, 64, 64, 64, 44), with histories and gradients so every column kind is compared
CONFIG = DatasetConfig(n=300, chunk_size=64, batch_size=32, seed=11, histories=8, gradients=True)


@pytest.fixture(scope="module")
def cluster():
    if ray.is_initialized():  # pragma: no cover - another module's cluster
        ray.shutdown()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("ray") / "local"
    make_dataset(CONFIG, out, backend="local", progress=False)
    return read_dataset(out, as_arrow=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_ray_equals_local_row_for_row(cluster, local_table, tmp_path, workers):
    out = tmp_path / f"ray{workers}"
    summary = make_dataset(CONFIG, out, backend="ray", workers=workers, progress=False)
    assert summary.chunks_computed == 5 and summary.backend == "ray"
    table = read_dataset(out, as_arrow=True)
    assert table.num_rows == 300 and table.schema == local_table.schema
    assert table.equals(local_table)  # same rows, same values, bit for bit
    card = read_card(out)
    assert card["status"] == "complete" and card["runs"][-1]["backend"] == "ray"
    assert card["runs"][-1]["workers"] == workers


def test_ray_resumes_a_local_run(cluster, local_table, tmp_path):
    out = tmp_path / "mixed"

    def stop_after_two(k, rows, seen=[]):  # noqa: B006 - a counter
        seen.append(k)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        make_dataset(CONFIG, out, backend="local", progress=False, on_chunk=stop_after_two)
    summary = make_dataset(CONFIG, out, backend="ray", workers=2, progress=False)
    assert (summary.chunks_computed, summary.chunks_skipped) == (3, 2)
    assert read_dataset(out, as_arrow=True).equals(local_table)
