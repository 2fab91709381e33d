"""Test-session setup.

Where this machine has no NVIDIA GPU, the CUDA driver's tests run in numba's CUDA simulator:
NUMBA_ENABLE_CUDASIM must be set before numba.cuda is first imported, so it is set here,
before any test module loads (it changes nothing for code that does not use numba.cuda).
"""

import os
from pathlib import Path

HAS_GPU_DEVICE = Path("/dev/nvidiactl").exists() or Path("/dev/nvidia0").exists()
if not HAS_GPU_DEVICE:
    os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
