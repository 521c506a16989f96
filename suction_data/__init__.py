"""Recording and dataset formats of the suction toolkit: episodes (MCAP) and datasets (Parquet)."""

from suction_data._version import __version__
from suction_data.errors import SuctionError

__all__ = ["SuctionError", "__version__"]
