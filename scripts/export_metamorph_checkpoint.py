#!/usr/bin/env python3
"""Converts a Metamorph checkpoint (.pt) into morphadapt's safetensors layout.

Metamorph saves `torch.save([actor_critic, ob_rms], path)`: a pickled module
plus the observation normaliser. This script loads it without Metamorph's
code installed (unknown classes are rebuilt as stand-ins from their pickled
state), takes the ActorCritic's state_dict (the names are already ours:
mu_net.limb_embed.weight, mu_net.pos_embedding.pe [12, 1, d], …, log_std),
and writes every tensor as f32 with metadata `nhead`. A plain state_dict
(.pt holding a dict of tensors) works too. The normaliser, when present, is
written as `ob_rms.<key>.mean|var|count` (or `ob_rms.mean|var|count`).

Usage: scripts/export_metamorph_checkpoint.py IN.pt OUT.safetensors [--nhead N]
"""
import argparse
import pickle
import sys

import numpy as np
import torch
import torch.nn as nn
from safetensors.torch import save_file

_stubs = {}


def _stub(module, name):
    key = (module, name)
    if key not in _stubs:
        # nn.Module's __setstate__ restores a pickled module's __dict__; for a
        # plain object (RunningMeanStd) it simply holds the attributes.
        _stubs[key] = type(name, (nn.Module,), {"__module__": module,
                                                "forward": lambda self, *a, **k: None})
    return _stubs[key]


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return super().find_class(module, name)
        except (ImportError, AttributeError):
            return _stub(module, name)


class _PickleModule:
    Unpickler = _Unpickler
    load = staticmethod(lambda f, **kw: _Unpickler(f, **kw).load())
    __name__ = "pickle"


def load_pt(path):
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception:
        return torch.load(path, map_location="cpu", weights_only=False, pickle_module=_PickleModule)


def as_tensor(x):
    if isinstance(x, torch.Tensor):
        return x.detach().to(torch.float32).contiguous()
    return torch.as_tensor(np.asarray(x, dtype=np.float32)).contiguous()


def rms_tensors(prefix, rms, out):
    if rms is None:
        return
    if isinstance(rms, dict):
        for k, v in rms.items():
            rms_tensors(f"{prefix}.{k}", v, out)
        return
    d = rms.__dict__
    for k in ("mean", "var", "count"):
        if k in d:
            t = as_tensor(d[k])
            out[f"{prefix}.{k}"] = t.reshape(1) if t.dim() == 0 else t


def find_nhead(model):
    for m in model.modules() if isinstance(model, nn.Module) else []:
        if isinstance(m, nn.MultiheadAttention):
            return m.num_heads
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--nhead", type=int, help="head count when the file does not tell (default 2)")
    args = ap.parse_args()
    obj = load_pt(args.input)
    ob_rms = None
    if isinstance(obj, (list, tuple)):
        model = obj[0]
        ob_rms = obj[1] if len(obj) > 1 else None
    else:
        model = obj
    if isinstance(model, nn.Module):
        sd = model.state_dict()
    elif isinstance(model, dict):
        sd = model.get("state_dict", model)
    else:
        sys.exit(f"{args.input}: neither a module, a [module, ob_rms] list nor a state_dict")
    tensors = {k: as_tensor(v) for k, v in sd.items()}
    for k in ("mu_net.limb_embed.weight", "v_net.limb_embed.weight", "log_std"):
        if k not in tensors:
            sys.exit(f"{args.input}: no tensor {k}; not a Metamorph ActorCritic")
    rms_tensors("ob_rms", ob_rms, tensors)
    nhead = args.nhead or find_nhead(model) or 2
    save_file(tensors, args.output, metadata={"nhead": str(nhead), "source": "metamorph"})
    print(f"wrote {args.output}: {len(tensors)} tensors, nhead {nhead}")


if __name__ == "__main__":
    main()
