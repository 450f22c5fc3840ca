from __future__ import annotations

import torch

# Denormals slow small CPU kernels down many times over (SPEC §7).
torch.set_flush_denormal(True)
# The physics and env tests work on tiny tensors (e.g. (32, 33) spectra): extra intra-op threads only
# spin. On a loaded 2-core machine, two threads made a float64 KS run up to ~100x slower in CPU time.
torch.set_num_threads(1)
