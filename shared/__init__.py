"""sensorimotor: learned perception-action mappings.

The library behind the services: PSOM (continuous associative memory), LLM
networks, SOM, Gabor-jet vision, neural zooming, kinematics, the hand model,
the service layer, messages and recording. Numeric modules do no network I/O.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("sensorimotor")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
