# Sourced by the gpu_check scripts: strict mode, the repository root, $PY, and a CUDA device.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PY=${PY:-.venv/bin/python}
$PY - <<'PY'
import torch
assert torch.cuda.is_available(), "no CUDA device: this check needs a GPU"
print(torch.cuda.get_device_name(0), "torch", torch.__version__)
PY
