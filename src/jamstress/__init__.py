"""jamstress: protocol-controlled DEM compression of frictional disks and their stress correlations."""

from ._version import __version__

from .errors import JamstressError
from .model import HertzMindlin
from .packing import Contacts, Packing, WallContacts
from .protocols import CompressionResult, CompressSettings, Compressor, compress, read_compression_log
from .simulation import Simulation
from . import io  # noqa: E402  (needs Packing)

__all__ = ["CompressSettings", "CompressionResult", "Compressor", "compress", "read_compression_log", "Contacts", "HertzMindlin", "JamstressError", "Packing", "Simulation", "WallContacts", "__version__"]
