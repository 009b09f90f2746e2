"""Writes the small seed inputs of the checkpoint and bundle fuzz targets (no torch needed):
a PyTorch-style zip checkpoint with one 2x2 float tensor under `state_dict`, and the first 64 KiB
of the default model bundle (its header and the start of its data)."""
import collections, pickle, struct, sys, types, zipfile

# Stand-ins with the names torch.save writes, so that pickle emits the same GLOBALs.
torch = types.ModuleType("torch"); utils = types.ModuleType("torch._utils")
class FloatStorage: pass
FloatStorage.__module__ = "torch"
def _rebuild_tensor_v2(*args): pass
_rebuild_tensor_v2.__module__ = "torch._utils"
torch.FloatStorage = FloatStorage; utils._rebuild_tensor_v2 = _rebuild_tensor_v2
sys.modules["torch"] = torch; sys.modules["torch._utils"] = utils

class Storage:
    def __init__(self, key, n): self.key, self.n = key, n
class Tensor:
    def __init__(self, storage, size, stride): self.s, self.size, self.stride = storage, size, stride
    def __reduce__(self):
        return (_rebuild_tensor_v2, (self.s, 0, self.size, self.stride, False, collections.OrderedDict()))

class Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", FloatStorage, obj.key, "cpu", obj.n)
        return None

import io
buf = io.BytesIO()
sd = collections.OrderedDict(w=Tensor(Storage("0", 4), (2, 2), (2, 1)))
Pickler(buf, protocol=2).dump({"state_dict": sd})
with zipfile.ZipFile("checkpoint/tiny.ckpt", "w", zipfile.ZIP_STORED) as z:
    z.writestr("archive/data.pkl", buf.getvalue())
    z.writestr("archive/data/0", struct.pack("<4f", 1.0, 2.0, 3.0, 4.0))
    z.writestr("archive/version", "3\n")

with open("../../assets/default.safetensors", "rb") as f:
    head = f.read(65536)
with open("bundle/default-head.safetensors", "wb") as f:
    f.write(head)
