"""The dataset layer: one trajectory type, its native HDF5 format, readers, sampling, checks."""

from .dataset import TrajectoryDataset
from .errors import DatasetError
from .formats import FORMATS, convert, detect_format, load_dataset, register_format
from .native import NativeWriter, read_native, save_dataset
from .sampling import gather_windows, sample_transitions, sample_windows
from .validation import float32_conversions, validate

__all__ = [
    "TrajectoryDataset", "DatasetError", "FORMATS", "convert", "detect_format", "load_dataset",
    "register_format", "NativeWriter", "read_native", "save_dataset", "gather_windows",
    "sample_transitions", "sample_windows", "validate", "float32_conversions",
]
