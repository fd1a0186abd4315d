#!/usr/bin/env python3
"""Checks `morphadapt policy forward|grad` against a PyTorch build of
Metamorph's ActorCritic (same module structure and state_dict names as
agrimgupta92/metamorph: TransformerModel with limb_embed, pos_embedding.pe,
transformer_encoder.layers[i] = pre-LN TransformerEncoderLayerResidual,
decoder / hfield_encoder.encoder nn.Sequential).

For each task and device it makes a fresh checkpoint with `policy init`,
loads it into the PyTorch model (strict), draws random padded inputs, runs our
binary, and compares in float64 on the PyTorch side:
  forward: mu on the real limbs' slots, val, logp   (max |diff| <= 1e-4)
  grad:    every trainable parameter's gradient and the loss scalars
           (max |diff| / max |torch grad| <= 1e-3 per tensor)
Usage: scripts/torch_metamorph.py [--bin target/debug/morphadapt]
       [--devices cpu,software] [--tasks flat,variable,obstacle] [--paper]
       [--checkpoint EXPORTED.safetensors --tasks NAME]
"""
import argparse
import math
import os
import subprocess
import sys
import tempfile

import torch
import torch.nn as nn
from safetensors.torch import load_file, save_file

FWD_TOL = 1e-4
GRAD_TOL = 1e-3


def make_mlp_default(dims, final_nonlinearity=True):
    layers = []
    for a, b in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    if not final_nonlinearity:
        layers.pop()
    return nn.Sequential(*layers)


class PositionalEncoding(nn.Module):
    def __init__(self, d, seq_len):
        super().__init__()
        self.pe = nn.Parameter(torch.randn(seq_len, 1, d))

    def forward(self, x):  # [S, B, d]; Metamorph's dropout is off (p = 0 here)
        return x + self.pe


class EncoderLayer(nn.Module):
    """Metamorph's TransformerEncoderLayerResidual without dropout."""

    def __init__(self, d, nhead, ff):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, nhead, dropout=0.0)
        self.linear1 = nn.Linear(d, ff)
        self.linear2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)

    def forward(self, src, key_padding_mask):
        s2 = self.norm1(src)
        s2, _ = self.self_attn(s2, s2, s2, key_padding_mask=key_padding_mask)
        src = src + s2
        s2 = self.norm2(src)
        return src + self.linear2(torch.relu(self.linear1(s2)))


class Encoder(nn.Module):
    def __init__(self, d, nhead, ff, n):
        super().__init__()
        self.layers = nn.ModuleList([EncoderLayer(d, nhead, ff) for _ in range(n)])

    def forward(self, x, key_padding_mask):
        for l in self.layers:
            x = l(x, key_padding_mask)
        return x


class HfieldEncoder(nn.Module):
    def __init__(self, dims):
        super().__init__()
        self.encoder = make_mlp_default(dims)

    def forward(self, x):
        return self.encoder(x)


class TransformerModel(nn.Module):
    def __init__(self, c, out):
        super().__init__()
        d = c["d"]
        self.d = d
        self.seq_len = c["limbs"]
        self.limb_embed = nn.Linear(c["limb_obs"], d)
        self.pos_embedding = PositionalEncoding(d, c["limbs"])
        self.transformer_encoder = Encoder(d, c["nhead"], c["ff"], c["layers"])
        din = d
        self.has_hfield = bool(c["hfield_dims"])
        if self.has_hfield:
            self.hfield_encoder = HfieldEncoder([c["hfield_dim"]] + c["hfield_dims"])
            din += c["hfield_dims"][-1]
        self.decoder = make_mlp_default([din] + c["decoder_dims"] + [out], final_nonlinearity=False)

    def forward(self, obs, obs_mask, hfield):
        # obs [S, B, f] (Metamorph is sequence-first)
        x = self.limb_embed(obs) * math.sqrt(self.d)
        _, bsz, _ = x.shape
        x = self.pos_embedding(x)
        x = self.transformer_encoder(x, obs_mask)
        if self.has_hfield:
            h = self.hfield_encoder(hfield).repeat(self.seq_len, 1).reshape(self.seq_len, bsz, -1)
            x = torch.cat([x, h], dim=2)
        out = self.decoder(x).permute(1, 0, 2)
        return out.reshape(bsz, -1)


class ActorCritic(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.seq_len = c["limbs"]
        self.v_net = TransformerModel(c, 1)
        self.mu_net = TransformerModel(c, 2)
        self.log_std = nn.Parameter(torch.zeros(1, 2 * c["limbs"]), requires_grad=False)

    def forward(self, proprio, obs_mask, act_mask, hfield, act=None):
        bsz = proprio.shape[0]
        obs_mask = obs_mask.bool()
        act_mask = act_mask.bool()
        obs = proprio.reshape(bsz, self.seq_len, -1).permute(1, 0, 2)
        limb_vals = self.v_net(obs, obs_mask, hfield)
        limb_vals = limb_vals * (1 - obs_mask.int())
        num_limbs = self.seq_len - torch.sum(obs_mask.int(), dim=1, keepdim=True)
        val = torch.divide(torch.sum(limb_vals, dim=1, keepdim=True), num_limbs)
        mu = self.mu_net(obs, obs_mask, hfield)
        pi = torch.distributions.Normal(mu, torch.exp(self.log_std))
        logp = None
        if act is not None:
            logp = pi.log_prob(act)
            logp[act_mask] = 0.0
            logp = logp.sum(-1, keepdim=True)
        return mu, val, logp


def config_from_state(sd, nhead):
    d, f = sd["mu_net.limb_embed.weight"].shape
    limbs = sd["mu_net.pos_embedding.pe"].shape[0]
    layers = 0
    while f"mu_net.transformer_encoder.layers.{layers}.linear1.weight" in sd:
        layers += 1
    ff = sd["mu_net.transformer_encoder.layers.0.linear1.weight"].shape[0]

    def seq(prefix):
        out, j = [], 0
        while f"{prefix}{j}.weight" in sd:
            out.append(tuple(sd[f"{prefix}{j}.weight"].shape))
            j += 2
        return out

    dec = seq("mu_net.decoder.")
    hf = seq("mu_net.hfield_encoder.encoder.")
    return dict(d=d, limb_obs=f, limbs=limbs, layers=layers, ff=ff, nhead=nhead,
                decoder_dims=[o for o, _ in dec[:-1]],
                hfield_dim=hf[0][1] if hf else 0, hfield_dims=[o for o, _ in hf])


def load_torch_model(path):
    from safetensors import safe_open
    with safe_open(path, "pt") as f:
        meta = f.metadata() or {}
    sd = {k: v for k, v in load_file(path).items()
          if k.startswith(("mu_net.", "v_net.")) or k == "log_std"}
    c = config_from_state(sd, int(meta.get("nhead", "2")))
    m = ActorCritic(c).double()
    m.load_state_dict({k: v.double() for k, v in sd.items()}, strict=True)
    return m, c


def random_inputs(c, bsz, gen):
    limbs, f = c["limbs"], c["limb_obs"]
    n_real = torch.randint(1, limbs + 1, (bsz,), generator=gen)
    n_real[0] = limbs  # one full robot
    n_real[1] = 1  # one single-limb robot
    obs_mask = (torch.arange(limbs)[None, :] >= n_real[:, None]).double()
    act_mask = obs_mask.repeat_interleave(2, dim=1).clone()
    # Real limbs with one joint only: their second slot is padding.
    one_joint = (torch.rand(bsz, limbs, generator=gen) < 0.3).double()
    act_mask[:, 1::2] = torch.maximum(act_mask[:, 1::2], one_joint)
    proprio = torch.randn(bsz, limbs * f, generator=gen, dtype=torch.float64)
    inp = {
        "proprioceptive": proprio,
        "obs_padding_mask": obs_mask,
        "act_padding_mask": act_mask,
    }
    if c["hfield_dims"]:
        inp["hfield"] = torch.randn(bsz, c["hfield_dim"], generator=gen, dtype=torch.float64)
    return inp


def ppo_loss(val, logp, b):
    clip = 0.2
    ratio = torch.exp(logp - b["logp_old"])
    surr1 = ratio * b["adv"]
    surr2 = torch.clamp(ratio, 1 - clip, 1 + clip) * b["adv"]
    pi_loss = -torch.min(surr1, surr2).mean()
    vclip = b["val"] + (val - b["val"]).clamp(-clip, clip)
    val_loss = 0.5 * torch.max((val - b["ret"]).pow(2), (vclip - b["ret"]).pow(2)).mean()
    return 0.5 * val_loss + pi_loss, pi_loss, val_loss


def f32_file(d, path):
    save_file({k: v.float().contiguous() for k, v in d.items()}, path)


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr}")
    return r


def check_case(args, task, device, tmp, results):
    name = f"{task}/{device}"
    ck = args.checkpoint or os.path.join(tmp, f"{task}.safetensors")
    if not os.path.exists(ck):
        cmd = [args.bin, "policy", "init", "--out", ck, "--task", task, "--seed", "7"]
        if task != "flat":
            cmd += ["--hfield-dim", str(args.hfield_dim)]
        if not args.paper:
            cmd += ["--d-model", "32", "--layers", "2", "--heads", "2", "--ff", "64"]
        run(cmd)
    model, c = load_torch_model(ck)
    # Metamorph's fresh decoder init (U(±0.01)) gives tiny outputs; widen it so
    # the comparison exercises every path with O(1) values.
    gen = torch.Generator().manual_seed(11)
    with torch.no_grad():
        for net in ((model.mu_net, model.v_net) if not args.checkpoint else ()):
            last = net.decoder[-1]
            last.weight.uniform_(-0.5, 0.5, generator=gen)
            last.bias.uniform_(-0.1, 0.1, generator=gen)
    sd = {k: v for k, v in model.state_dict().items()}
    ck2 = os.path.join(tmp, f"{task}_wide.safetensors")
    from safetensors import safe_open
    with safe_open(ck, "pt") as f:
        meta = f.metadata()
    save_file({k: v.float().contiguous() for k, v in sd.items()}, ck2, metadata=meta)
    # Our f32 checkpoint is the truth: round the PyTorch copy to it.
    model, c = load_torch_model(ck2)

    inp = random_inputs(c, args.batch, gen)
    inp = {k: v.float().double() for k, v in inp.items()}
    bsz = args.batch
    with torch.no_grad():
        mu0, _, _ = model(inp["proprioceptive"], inp["obs_padding_mask"],
                          inp["act_padding_mask"], inp.get("hfield"))
    act = (mu0 + 0.9 * torch.randn(mu0.shape, generator=gen, dtype=torch.float64)).float().double()
    fwd_in = dict(inp, act=act)
    obs_path = os.path.join(tmp, "obs.safetensors")
    out_path = os.path.join(tmp, "fwd_out.safetensors")
    f32_file(fwd_in, obs_path)
    run([args.bin, "policy", "forward", "--checkpoint", ck2, "--obs", obs_path, "--out", out_path,
         "--device", device])
    ours = load_file(out_path)
    with torch.no_grad():
        mu, val, logp = model(inp["proprioceptive"], inp["obs_padding_mask"],
                              inp["act_padding_mask"], inp.get("hfield"), act)
    real_slots = (1 - inp["obs_padding_mask"]).repeat_interleave(2, dim=1).bool()
    err_mu = (ours["mu"].double() - mu)[real_slots].abs().max().item()
    err_val = (ours["val"].double() - val).abs().max().item()
    err_logp = (ours["logp"].double() - logp).abs().max().item()
    for k, e in [("mu", err_mu), ("val", err_val), ("logp", err_logp)]:
        results.append((name, f"forward {k}", e, FWD_TOL, e <= FWD_TOL))

    # ---- grad: keep ratios and value deltas away from the clip kinks ----
    with torch.no_grad():
        r_choice = torch.tensor([0.5, 0.9, 1.1, 1.5], dtype=torch.float64)
        ratio = r_choice[torch.randint(0, 4, (bsz, 1), generator=gen)]
        logp_old = logp - torch.log(ratio)
        dv = torch.tensor([-0.5, -0.1, 0.1, 0.5], dtype=torch.float64)
        val_old = val - dv[torch.randint(0, 4, (bsz, 1), generator=gen)]
        ret = val + torch.randn(bsz, 1, generator=gen, dtype=torch.float64)
        adv = torch.randn(bsz, 1, generator=gen, dtype=torch.float64)
        adv = (adv - adv.mean()) / (adv.std() + 1e-5)
    batch = dict(fwd_in, logp_old=logp_old, val=val_old, ret=ret, adv=adv)
    batch = {k: v.float().double() for k, v in batch.items()}
    bt_path = os.path.join(tmp, "batch.safetensors")
    g_path = os.path.join(tmp, "grad_out.safetensors")
    f32_file(batch, bt_path)
    run([args.bin, "policy", "grad", "--checkpoint", ck2, "--batch", bt_path, "--out", g_path,
         "--device", device])
    ours = load_file(g_path)
    model.zero_grad()
    mu, val, logp = model(batch["proprioceptive"], batch["obs_padding_mask"],
                          batch["act_padding_mask"], batch.get("hfield"), batch["act"])
    loss, pi_loss, val_loss = ppo_loss(val, logp, batch)
    loss.backward()
    for k, v in [("loss", loss), ("pi_loss", pi_loss), ("val_loss", val_loss)]:
        e = abs(ours[k].double().item() - v.item()) / max(abs(v.item()), 1e-6)
        results.append((name, f"grad scalar {k}", e, GRAD_TOL, e <= GRAD_TOL))
    worst, worst_name, missing = 0.0, "", []
    for pname, p in model.named_parameters():
        if not p.requires_grad:
            if pname in ours:
                missing.append(f"{pname} (frozen, but ours has a gradient)")
            continue
        if pname not in ours:
            missing.append(pname)
            continue
        g = p.grad if p.grad is not None else torch.zeros_like(p)
        scale = g.abs().max().item()
        e = (ours[pname].double() - g).abs().max().item() / max(scale, 1e-8)
        if e > worst:
            worst, worst_name = e, pname
    results.append((name, f"grad params (worst {worst_name})", worst, GRAD_TOL, worst <= GRAD_TOL))
    results.append((name, "grad names", float(len(missing)), 0, not missing))
    if missing:
        print(f"{name}: missing gradients: {missing}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default="target/debug/morphadapt")
    ap.add_argument("--devices", default="cpu,software")
    ap.add_argument("--tasks", default="flat,variable,obstacle")
    ap.add_argument("--batch", type=int, default=24)
    ap.add_argument("--hfield-dim", type=int, default=40)
    ap.add_argument("--paper", action="store_true", help="paper-size model (slower)")
    ap.add_argument("--checkpoint", help="check this (e.g. exported Metamorph) checkpoint instead "
                    "of fresh ones; --tasks then only names the case")
    args = ap.parse_args()
    torch.manual_seed(0)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks.split(","):
            for device in args.devices.split(","):
                try:
                    check_case(args, task, device, tmp, results)
                except RuntimeError as e:
                    results.append((f"{task}/{device}", f"ran: {str(e).strip().splitlines()[-1]}",
                                    float("nan"), 0, False))
    print(f"{'case':<18} {'check':<58} {'error':>10} {'tol':>8}  result")
    for case, check, err, tol, ok in results:
        print(f"{case:<18} {check:<58} {err:>10.2e} {tol:>8.0e}  {'PASS' if ok else 'FAIL'}")
    n_fail = sum(1 for r in results if not r[4])
    print(f"summary: {len(results) - n_fail}/{len(results)} checks passed")
    sys.exit(1 if n_fail else 0)


if __name__ == "__main__":
    main()
