"""A stand-alone first-stage loop for quick recipe search on validation actors (not the library).

The EgoWholeBody-style ``cpu`` first stage rebuilt in ~150 lines on a packed in-memory copy of the
left views (``pack_left_views.py``): the library's ResNet trunk, a x2 head, soft-argmax, range
depth and the batch cameras' unprojection, the 3D squared loss plus the 2D term (weight 3),
AdamW with a one-cycle cosine schedule. Trains on actors 0-45 and scores actors 46-52 of the
demo's data (all of them training actors of the demo: its test actors 53-59 are never read
unless ``--test``). One torch thread per run, two runs side by side on the 2-core machine. The
table in docs/results.md ("Validation runs of the stand-alone loop") came from:

    python docs/experiments/first_stage_loop.py --name lib --aug lib
    python docs/experiments/first_stage_loop.py --name libplus --aug libplus
    python docs/experiments/first_stage_loop.py --name lib_rot30 --aug lib --rot 30
    python docs/experiments/first_stage_loop.py --name base
    python docs/experiments/first_stage_loop.py --name ce1 --cew 1
    python docs/experiments/first_stage_loop.py --name strong --aug strong
    python docs/experiments/first_stage_loop.py --name split_action --split action
    python docs/experiments/first_stage_loop.py --name fpn4_ce5 --head fpn4 --cew 5 --aug strong
    python docs/experiments/first_stage_loop.py --name l2 --loss l2 --aug strong
    python docs/experiments/first_stage_loop.py --name reg --reg 1 --aug strong

The second table ("Motion diversity, mirrored views, the stride-4 head, the pose branch") came
from, on packs of the demo's data and of two variants with more, shorter actions (``egogeom
synth --preset small --actors 60 --sessions 1 --resolution 96 --seed 0`` with ``--actions 9
--frames 15:19`` and ``--actions 18 --frames 8:10``; left and right views packed separately):

    python docs/experiments/first_stage_loop.py --name mirror --aug libplus --mirror right96.npz
    python docs/experiments/first_stage_loop.py --name flip05 --aug libplus --flip 0.5
    python docs/experiments/first_stage_loop.py --name mirror_gate --aug libplus --gate 1 \
        --mirror right96.npz
    python docs/experiments/first_stage_loop.py --name mirror_fpn4lite_ce5 --aug libplus \
        --head fpn4lite --cew 5 --mirror right96.npz
    (the same with --data d9l.npz --mirror d9r.npz, and d18l.npz / d18r.npz)

``--mirror R``: also train on the right views of pack ``R`` mirrored (image flipped, ``cx ->
95 - cx``, joints ``x -> -x`` with left and right swapped); ``--flip p``: mirror the left image
itself with probability ``p``; ``--gate 1``: the pose branch (pooled-feature regression around
the training mean, per-joint gate); ``--head fpn4lite``: the stride-4 head with skips.

``--aug``: ``basic`` (gain, offset and channel gains), ``strong`` (basic + channel permutation,
20 % grey, noise, cutout 0.5), ``lib`` (egogeom_models.augment.photometric_augment at 0.5, the
preset's), ``libplus`` (lib + shuffle_channels 1.0 + cutout 0.5). Each run appends a JSON line to
``--log``.
"""

import argparse
import json
import math
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from egogeom.cameras import KannalaBrandt
from egogeom.keypoints import cells_to_pixels, integrate_depth, soft_argmax
from egogeom_models.augment import cutout, photometric_augment, shuffle_channels
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig

p = argparse.ArgumentParser()
p.add_argument("--name", required=True)
p.add_argument("--steps", type=int, default=3000)
p.add_argument("--bs", type=int, default=16)
p.add_argument("--lr", type=float, default=1e-3)
p.add_argument("--width", type=int, default=16)
p.add_argument("--head", default="up1")
p.add_argument("--uvw", type=float, default=3.0)
p.add_argument("--cew", type=float, default=0.0)
p.add_argument("--sigma", type=float, default=1.0)
p.add_argument("--reg", type=float, default=0.0)
p.add_argument("--photo", type=float, default=0.5)
p.add_argument("--test", action="store_true")
p.add_argument("--data", default="left96.npz")
p.add_argument("--log", default="first_stage_loop.jsonl")
p.add_argument("--blocks", default="1,1,1")
p.add_argument("--hidden", type=int, default=64)
p.add_argument("--aug", default="basic")
p.add_argument("--rot", type=float, default=0.0)
p.add_argument("--rotp", type=float, default=1.0)
p.add_argument("--loss", default="mse")
p.add_argument("--split", default="actor")
p.add_argument("--threads", type=int, default=1)
p.add_argument("--mirror", default="")
p.add_argument("--flip", type=float, default=0.0)
p.add_argument("--gate", type=int, default=0)
a = p.parse_args()
torch.set_num_threads(a.threads)
torch.manual_seed(0)
np.random.seed(0)
z = np.load(a.data)
act = z["actor"]
tr = act < 46 if not a.test else act < 53
ev = (act >= 46) & (act < 53) if not a.test else act >= 53
if a.split == "action":
    an = z["action"]
    tr = (act < 46) & (an != 2)
    ev = (act < 46) & (an == 2)
IM = torch.from_numpy(z["images"])
JC = torch.from_numpy(z["joints"]).float()
KK = torch.from_numpy(z["kk"]).float()
DD = torch.from_numpy(z["dd"]).float()
PERM = [0, 4, 5, 6, 1, 2, 3, 11, 12, 13, 14, 7, 8, 9, 10]
N0 = len(act)
if a.mirror:
    zr = np.load(a.mirror)
    IM = torch.cat([IM, torch.from_numpy(zr["images"][..., ::-1].copy())])
    jr = torch.from_numpy(zr["joints"]).float()[:, PERM] * torch.tensor([-1.0, 1.0, 1.0])
    JC = torch.cat([JC, jr])
    kr = torch.from_numpy(zr["kk"]).float().clone()
    kr[:, 2] = 95.0 - kr[:, 2]
    KK = torch.cat([KK, kr])
    DD = torch.cat([DD, torch.from_numpy(zr["dd"]).float()])
    tr = np.concatenate([tr, tr])
    ev = np.concatenate([ev, np.zeros_like(ev)])


def cams(idx, fl=None):
    k = KK[idx]
    if fl is not None:
        k = k.clone()
        k[:, 2] = torch.where(fl, 95.0 - k[:, 2], k[:, 2])
    return KannalaBrandt(
        fx=k[:, 0],
        fy=k[:, 1],
        cx=k[:, 2],
        cy=k[:, 3],
        skew=torch.zeros(len(k)),
        k=DD[idx],
        width=96,
        height=96,
    )


tri = np.nonzero(tr)[0]
evi = np.nonzero(ev)[0]
mean = JC[tri[tri < N0]].mean(0)
MEAN = JC[tri].mean(0)
mp = (JC[evi] - mean).norm(dim=-1).mean().item() * 1000
# GT uv
with torch.no_grad():
    UV = torch.zeros(len(JC), 15, 2)
    INS = torch.zeros(len(JC), 15, dtype=torch.bool)
    for s in range(0, len(JC), 1024):
        i = np.arange(s, min(s + 1024, len(JC)))
        uv, v = cams(i).project(JC[i])
        UV[i] = uv
        INS[i] = (
            v
            & (uv[..., 0] > -0.5)
            & (uv[..., 0] < 95.5)
            & (uv[..., 1] > -0.5)
            & (uv[..., 1] < 95.5)
        )


class Net(nn.Module):
    def __init__(s):
        super().__init__()
        s.trunk = ResNetTrunk(
            TrunkConfig(
                arch="resnet18", width=a.width, blocks=tuple(int(x) for x in a.blocks.split(","))
            )
        )
        c3 = s.trunk.out_channels
        h = a.hidden
        J = 15
        if a.head == "up1":
            s.h = nn.Sequential(
                nn.Conv2d(c3, h, 3, padding=1),
                nn.ReLU(True),
                nn.Upsample(scale_factor=2, mode="bilinear"),
                nn.Conv2d(h, h, 3, padding=1),
                nn.ReLU(True),
            )
        if a.head == "fpn4lite":
            s.h = nn.Sequential(
                nn.Conv2d(c3, h, 3, padding=1),
                nn.ReLU(True),
                nn.Upsample(scale_factor=2, mode="bilinear"),
                nn.Conv2d(h, h, 3, padding=1),
                nn.ReLU(True),
            )
            s.l2 = nn.Conv2d(a.width * 2, h, 1)
            s.l1 = nn.Conv2d(a.width, h, 1)
        elif a.head in ("fpn8", "fpn4"):
            c1 = a.width
            c2 = a.width * 2
            s.l3 = nn.Conv2d(c3, h, 1)
            s.l2 = nn.Conv2d(c2, h, 1)
            s.l1 = nn.Conv2d(c1, h, 1)
            s.s2 = nn.Sequential(nn.Conv2d(h, h, 3, padding=1), nn.ReLU(True))
            s.s1 = nn.Sequential(nn.Conv2d(h, h, 3, padding=1), nn.ReLU(True))
        s.out = nn.Conv2d(h, 2 * J, 1 if a.head == 'fpn4lite' else 3, padding=0 if a.head == 'fpn4lite' else 1)
        nn.init.normal_(s.out.weight, std=1e-3)
        nn.init.zeros_(s.out.bias)
        s.beta = nn.Parameter(torch.ones(J))
        if a.gate:
            s.gh = nn.Sequential(nn.Linear(c3, 128), nn.ReLU(True), nn.Linear(128, J * 4))
            nn.init.zeros_(s.gh[-1].weight)
            nn.init.zeros_(s.gh[-1].bias)
            with torch.no_grad():
                s.gh[-1].bias[J * 3 :] = 3.0
        if a.reg > 0:
            s.regh = nn.Sequential(nn.Linear(c3, 256), nn.ReLU(True), nn.Linear(256, J * 3))
            nn.init.zeros_(s.regh[-1].weight)
            nn.init.zeros_(s.regh[-1].bias)

    def forward(s, x, cam):
        t = s.trunk
        f1 = t.layer1(t.stem(x))
        f2 = t.layer2(f1)
        f3 = t.layer3(f2)
        if a.head == "up1":
            m = s.h(f3)
        elif a.head == "fpn4lite":
            m = s.h(f3) + s.l2(f2)
            m = F.relu(F.interpolate(m, scale_factor=2, mode="bilinear") + s.l1(f1))
        else:
            m = F.relu(s.l3(f3))
            m = F.interpolate(m, scale_factor=2, mode="bilinear") + s.l2(f2)
            m = s.s2(m)
            if a.head == "fpn4":
                m = F.interpolate(m, scale_factor=2, mode="bilinear") + s.l1(f1)
                m = s.s1(m)
        o = s.out(m)
        J = 15
        heat, dep = o[:, :J], o[:, J:] + 1.0
        co, pr = soft_argmax(heat, s.beta)
        hh, ww = heat.shape[-2:]
        uv = cells_to_pixels(co, (ww, hh), (96, 96))
        d = integrate_depth(dep, pr)
        pts, _ = cam.unproject_depth(uv, d, kind="range")
        reg = s.regh(f3.mean((-2, -1))).view(-1, J, 3) if a.reg > 0 else None
        if a.gate:
            gg = s.gh(f3.mean((-2, -1)))
            off = gg[:, : J * 3].view(-1, J, 3)
            g = torch.sigmoid(gg[:, J * 3 :])[..., None]
            pts = g * pts + (1 - g) * ((MEAN if a.gate == 1 else 0.0) + off)
        return pts, uv, pr, reg


net = Net().to(memory_format=torch.channels_last)
opt = torch.optim.AdamW(net.parameters(), lr=a.lr, weight_decay=1e-5)
sched = torch.optim.lr_scheduler.OneCycleLR(
    opt, max_lr=a.lr, total_steps=a.steps, pct_start=0.05, anneal_strategy="cos"
)
STEP = [0]


def prep(idx, train):
    if train and a.aug.startswith("lib"):
        u8 = photometric_augment(IM[idx], 0.5, STEP[0])
        if a.aug == "libplus":
            u8 = cutout(shuffle_channels(u8, 1.0, STEP[0] + 1), 0.5, STEP[0] + 2)
        return ((u8.float() / 255 - 0.45) / 0.25).contiguous(memory_format=torch.channels_last)
    x = IM[idx].float() / 255
    if train and a.photo > 0:
        B = len(idx)
        g = 1 + a.photo * 0.4 * (torch.rand(B, 1, 1, 1) * 2 - 1)
        b = a.photo * 0.1 * (torch.rand(B, 1, 1, 1) * 2 - 1)
        c = 1 + a.photo * 0.2 * (torch.rand(B, 3, 1, 1) * 2 - 1)
        x = (x * g * c + b).clamp(0, 1)
        if a.aug == "strong":
            perm = torch.stack([torch.randperm(3) for _ in range(B)])
            x = torch.gather(x, 1, perm[:, :, None, None].expand_as(x))
            gray = (torch.rand(B, 1, 1, 1) < 0.2).float()
            x = gray * x.mean(1, keepdim=True) + (1 - gray) * x
            x = (x + 0.03 * torch.randn_like(x)).clamp(0, 1)
            for k in range(B):
                if np.random.rand() < 0.5:
                    h, w = np.random.randint(8, 32, 2)
                    y0, x0 = np.random.randint(0, 96 - h), np.random.randint(0, 96 - w)
                    x[k, :, y0 : y0 + h, x0 : x0 + w] = torch.rand(3, 1, 1)
    return ((x - 0.45) / 0.25).contiguous(memory_format=torch.channels_last)


YY, XX = torch.meshgrid(torch.arange(96.0), torch.arange(96.0), indexing="ij")
PIX = torch.stack([XX, YY], -1).reshape(1, -1, 2)


def rotate(x, idx, gt):
    B = len(idx)
    phi = (torch.rand(B) * 2 - 1) * math.radians(a.rot) * (torch.rand(B) < a.rotp).float()
    c, s_ = torch.cos(phi), torch.sin(phi)
    R = torch.zeros(B, 3, 3)
    R[:, 0, 0] = c
    R[:, 0, 1] = -s_
    R[:, 1, 0] = s_
    R[:, 1, 1] = c
    R[:, 2, 2] = 1
    cam = cams(idx)
    rays, v = cam.unproject(PIX.expand(B, -1, -1))
    src = torch.einsum("bji,bnj->bni", R, rays)  # R^T ray
    uvs, vs = cam.project(src)
    ok = (v & vs).float()
    grid = ((uvs + 0.5) / 96 * 2 - 1).view(B, 96, 96, 2)
    x = x * 0.25 + 0.45
    xo = F.grid_sample(
        x, grid, mode="bilinear", padding_mode="zeros", align_corners=False
    ) * ok.view(B, 1, 96, 96)
    xo = (xo - 0.45) / 0.25
    gt2 = torch.einsum("bij,bnj->bni", R, gt)
    uv, vv = cam.project(gt2)
    ins = vv & (uv[..., 0] > -0.5) & (uv[..., 0] < 95.5) & (uv[..., 1] > -0.5) & (uv[..., 1] < 95.5)
    return xo, gt2, uv, ins


def gauss_target(uv, ins, hh, ww):
    co = (uv + 0.5) / torch.tensor([96 / ww, 96 / hh]) - 0.5
    ys = torch.arange(hh).float()
    xs = torch.arange(ww).float()
    g = torch.exp(
        -(
            (xs[None, None, None, :] - co[..., 0, None, None]) ** 2
            + (ys[None, None, :, None] - co[..., 1, None, None]) ** 2
        )
        / (2 * a.sigma**2)
    )
    return g / g.sum((-2, -1), keepdim=True).clamp_min(1e-12)


t0 = time.time()
hist = []
for step in range(a.steps):
    idx = np.random.choice(tri, a.bs)
    x = prep(idx, True)
    gt = JC[idx]
    if a.flip > 0:
        fl_ = torch.from_numpy(np.random.rand(a.bs) < a.flip)
        x = torch.where(fl_[:, None, None, None], x.flip(-1), x).contiguous(memory_format=torch.channels_last)
        gt = torch.where(fl_[:, None, None], gt[:, PERM] * torch.tensor([-1.0, 1.0, 1.0]), gt)
    UVb = UV[idx]
    INSb = INS[idx]
    fl = None
    if a.flip > 0:
        UVb = torch.where(fl_[:, None, None], UVb[:, PERM] * torch.tensor([-1.0, 1.0]) + torch.tensor([95.0, 0.0]), UVb)
        INSb = torch.where(fl_[:, None], INSb[:, PERM], INSb)
        fl = fl_
    if a.rot > 0:
        x, gt, UVb, INSb = rotate(x.contiguous(), idx, gt)
        x = x.contiguous(memory_format=torch.channels_last)
    pts, uv, pr, reg = net(x, cams(idx, fl))
    loss = (
        ((pts - gt) ** 2).sum(-1).mean()
        if a.loss == "mse"
        else (pts - gt).norm(dim=-1).mean() * 0.3
    )
    ins = INSb
    uvt = torch.where(ins[..., None], UVb, uv.detach())
    loss = loss + a.uvw * ((((uv - uvt) / 96) ** 2).sum(-1) * ins).sum() / ins.sum().clamp_min(1)
    if a.cew > 0:
        tg = gauss_target(UVb, ins, *pr.shape[-2:])
        ce = -(tg * torch.log(pr.clamp_min(1e-12))).sum((-2, -1))
        loss = loss + a.cew * (ce * ins).sum() / ins.sum().clamp_min(1) * 0.01
    if reg is not None:
        loss = loss + a.reg * ((mean + reg - gt) ** 2).sum(-1).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    sched.step()
    STEP[0] += 1
    hist.append((pts - gt).norm(dim=-1).mean().item() * 1000)
    if step % 500 == 0:
        print(step, np.mean(hist[-100:]), time.time() - t0, flush=True)
net.eval()
E = []
ER = []
U = []
with torch.no_grad():
    for s in range(0, len(evi), 128):
        i = evi[s : s + 128]
        pts, uv, pr, reg = net(prep(i, False), cams(i))
        E.append((pts - JC[i]).norm(dim=-1))
        U.append(((uv - UV[i]).norm(dim=-1), INS[i]))
        if reg is not None:
            ER.append((mean + reg - JC[i]).norm(dim=-1))
E = torch.cat(E)
res = dict(
    vars(a),
    mpjpe=E.mean().item() * 1000,
    mean_pose=mp,
    ratio=E.mean().item() * 1000 / mp,
    train_last=np.mean(hist[-200:]),
    sec=time.time() - t0,
    uv_med=torch.cat([u[0][u[1]] for u in U]).median().item(),
    per_joint=[round(x * 1000, 1) for x in E.mean(0).tolist()],
    mp_joint=[round(x * 1000, 1) for x in (JC[evi] - mean).norm(dim=-1).mean(0).tolist()],
)
if ER:
    res["reg_mpjpe"] = torch.cat(ER).mean().item() * 1000
print(json.dumps(res))
open(a.log, "a").write(json.dumps(res) + "\n")
