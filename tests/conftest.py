"""Suite-wide settings: one torch thread per test process (CI has 2 cores)."""

import torch

torch.set_num_threads(1)
