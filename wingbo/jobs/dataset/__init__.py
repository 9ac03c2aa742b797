"""Datasets of evaluated designs for learned surrogates (``wingbo dataset``; docs/datasets.md).

One module per role:

* ``config``: ``DatasetConfig`` (a ``HoverSpec`` plus the dataset's own settings), the
  default chunk size and output folder, the format version;
* ``sampling``: the per-chunk Sobol / uniform / Latin-hypercube samplers;
* ``schema``: the columns (units, descriptions) and the Arrow schema;
* ``compute``: evaluate one chunk -> an Arrow table;
* ``store``: the part files, the dataset card, ``read_card`` and ``read_dataset``;
* ``job``: ``make_dataset`` (orchestration, progress, resume, the local and Ray backends).

    >>> from wingbo.jobs.dataset import DatasetConfig, make_dataset, read_dataset
    >>> make_dataset(DatasetConfig(n=100_000), "datasets/sobol-100000-seed0")   # doctest: +SKIP
    >>> df = read_dataset("datasets/sobol-100000-seed0")                          # doctest: +SKIP
"""

from wingbo.jobs.dataset.compute import compute_chunk
from wingbo.jobs.dataset.config import FORMAT_VERSION, DatasetConfig, default_chunk_size, default_out_dir
from wingbo.jobs.dataset.job import DatasetSummary, make_dataset
from wingbo.jobs.dataset.sampling import sample_chunk
from wingbo.jobs.dataset.schema import ColumnInfo, dataset_schema
from wingbo.jobs.dataset.store import CARD_NAME, read_card, read_dataset, write_part

__all__ = [
    "DatasetConfig", "DatasetSummary", "ColumnInfo", "make_dataset", "read_dataset", "read_card",
    "dataset_schema", "sample_chunk", "compute_chunk", "write_part", "default_chunk_size",
    "default_out_dir", "CARD_NAME", "FORMAT_VERSION",
]
