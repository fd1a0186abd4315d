#!/usr/bin/env python3
"""Times what `morphadapt bench train` times, in PyTorch (CPU, 2 threads by
default): Metamorph's paper-size flat ActorCritic (d 128, 5 layers, 2 heads,
FF 1024), one PPO minibatch of 5120 samples (forward + Metamorph's loss +
backward + clip_grad_norm_ + Adam) and one rollout forward of 32 envs.
Prints JSON {"update_samples_per_s", "rollout_samples_per_s", "params"}.
Usage: scripts/bench_torch.py [--threads 2] [--iters 3] [--device cpu|cuda]
"""
import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_metamorph import ActorCritic, ppo_loss  # noqa: E402


def random_obs(bsz, limbs, f, gen):
    n = torch.randint(3, limbs + 1, (bsz,), generator=gen)
    obs_mask = (torch.arange(limbs)[None, :] >= n[:, None]).float()
    act_mask = obs_mask.repeat_interleave(2, dim=1).clone()
    second = (torch.rand(bsz, limbs, generator=gen) < 0.4).float()
    act_mask[:, 1::2] = torch.maximum(act_mask[:, 1::2], second)
    proprio = (torch.rand(bsz, limbs, f, generator=gen) * 2 - 1) * (1 - obs_mask)[:, :, None]
    return proprio.reshape(bsz, -1), obs_mask, act_mask


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--rollout-iters", type=int, default=50)
    ap.add_argument("--batch", type=int, default=5120)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    c = dict(d=128, limb_obs=52, limbs=12, layers=5, ff=1024, nhead=2,
             decoder_dims=[], hfield_dim=0, hfield_dims=[])
    torch.manual_seed(0)
    m = ActorCritic(c).to(dev)
    with torch.no_grad():
        m.log_std.fill_(torch.log(torch.tensor(0.9)).item())
    params = sum(p.numel() for p in m.parameters())
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=3e-4, eps=1e-5)
    gen = torch.Generator().manual_seed(1)
    bs = args.batch
    proprio, om, am = (t.to(dev) for t in random_obs(bs, 12, 52, gen))
    act = (torch.rand(bs, 24, generator=gen) * 2 - 1).to(dev)
    b = dict(logp_old=(torch.rand(bs, 1, generator=gen) * 2 - 21).to(dev),
             val=(torch.rand(bs, 1, generator=gen) * 0.2 - 0.1).to(dev),
             ret=(torch.rand(bs, 1, generator=gen) * 2 - 1).to(dev),
             adv=(torch.rand(bs, 1, generator=gen) * 2 - 1).to(dev))

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    def update():
        _, val, logp = m(proprio, om, am, None, act)
        loss, _, _ = ppo_loss(val, logp, b)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 0.5)
        opt.step()

    update()
    sync()
    t0 = time.perf_counter()
    for _ in range(args.iters):
        update()
    sync()
    update_s = (time.perf_counter() - t0) / args.iters

    rp, rom, ram = random_obs(args.envs, 12, 52, gen)

    @torch.no_grad()
    def rollout():
        mu, val, _ = m(rp.to(dev), rom.to(dev), ram.to(dev), None)
        mu.cpu(), val.cpu()

    rollout()
    t0 = time.perf_counter()
    for _ in range(args.rollout_iters):
        rollout()
    rollout_s = (time.perf_counter() - t0) / args.rollout_iters
    print(json.dumps({
        "update_samples_per_s": bs / update_s,
        "rollout_samples_per_s": args.envs / rollout_s,
        "params": params,
        "device": str(dev) if dev.type == "cpu" else torch.cuda.get_device_name(),
        "threads": args.threads,
        "update_s": update_s,
        "rollout_s": rollout_s,
    }))


if __name__ == "__main__":
    main()
