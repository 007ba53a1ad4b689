"""One torch thread: the test machine has two cores shared with other work."""

import torch

torch.set_num_threads(1)
