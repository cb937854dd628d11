"""What the benchmarks share: where the real CMEMS data lies, and the kernels `bloomtrack train` found on it
(bloomtrack.examples: the copy bloomtrack ships, which the tests use too)."""

from __future__ import annotations

from pathlib import Path

from bloomtrack.examples import EXAMPLE_DATA, KERNELS
from bloomtrack.gp.training import KernelFit

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = EXAMPLE_DATA
LOW_RES_KERNEL_FILE = KERNELS / "pori_2021-04-17_model.json"  # the 3 low-res model days before 17 April 2021
OLCI_KERNEL_FILE = KERNELS / "pori_2021-04-17_olci300m.json"  # the 3 OLCI 300 m days before (the mission's scale)
LOW_RES_KERNEL = KernelFit.load(LOW_RES_KERNEL_FILE)
OLCI_KERNEL = KernelFit.load(OLCI_KERNEL_FILE)
