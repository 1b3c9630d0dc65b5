"""RoMo labelling networks (torch; training only, never imported by the add-on).

One backbone for all stages: an input MLP on xyz, then layers alternating global
self-attention and local aggregation (EdgeConv: kNN in feature space, edge features
[x_i, x_j - x_i], MLP, max over the neighbours). Padding is handled by a float mask
[B, P] (1 = real point): padded points are never attended to, never chosen as
neighbours while real ones remain, and are excluded from pooling.
"""

import torch
from torch import nn

NEG = -1e4  # "minus infinity" that stays finite through exp/logsumexp and ONNX


class Attention(nn.Module):
    def __init__(self, c, heads):
        super().__init__()
        self.h, self.d = heads, c // heads
        self.qkv = nn.Linear(c, 3 * c)
        self.out = nn.Linear(c, c)
        self.n1, self.n2 = nn.LayerNorm(c), nn.LayerNorm(c)
        self.ff = nn.Sequential(nn.Linear(c, 2 * c), nn.GELU(), nn.Linear(2 * c, c))

    def forward(self, x, mask):
        B, P, C = x.shape
        q, k, v = self.qkv(self.n1(x)).reshape(B, P, 3, self.h, self.d).permute(2, 0, 3, 1, 4)
        att = (q @ k.transpose(-1, -2)) * (self.d ** -0.5)  # [B, h, P, P]
        att = att + (1.0 - mask)[:, None, None, :] * NEG
        y = (att.softmax(-1) @ v).transpose(1, 2).reshape(B, P, C)
        x = x + self.out(y)
        return x + self.ff(self.n2(x))


class LocalAggregation(nn.Module):
    def __init__(self, c, k):
        super().__init__()
        self.k = k
        self.norm = nn.LayerNorm(c)
        self.mlp = nn.Sequential(nn.Linear(2 * c, c), nn.GELU(), nn.Linear(c, c))

    def forward(self, x, mask):
        B, P, C = x.shape
        h = self.norm(x)
        # squared feature distances; padded candidates pushed to the end, self excluded
        sq = (h * h).sum(-1)
        d = sq[:, :, None] + sq[:, None, :] - 2.0 * h @ h.transpose(1, 2)
        d = d + (1.0 - mask)[:, None, :] * 1e6 + torch.eye(P, dtype=x.dtype)[None] * 1e5
        idx = torch.topk(-d, self.k, dim=-1).indices  # [B, P, k]
        flat = idx + (torch.arange(B)[:, None, None] * P)
        nmask = mask.reshape(B * P)[flat.reshape(-1)].reshape(B, P, self.k) > 0.5
        # a padded neighbour (fewer than k real points) is replaced by the nearest one: a
        # repeated neighbour leaves the max unchanged, and no edge needs a mask term
        flat = torch.where(nmask, flat, flat[..., :1]).permute(2, 0, 1)  # [k, B, P]
        # mlp(cat[h_i, h_j - h_i]) with its first layer split: W [h_i, h_j - h_i] =
        # (W_a - W_b) h_i + W_b h_j, so that layer runs per point, not per edge;
        # edges laid out [k, B, P, C] so the max over neighbours reduces whole slices
        first, act, second = self.mlp
        w_a, w_b = first.weight[:, :C], first.weight[:, C:]
        own = h @ (w_a - w_b).t() + first.bias
        other = (h @ w_b.t()).reshape(B * P, C)[flat.reshape(-1)].reshape(self.k, B, P, C)
        # the second layer's bias is the same on every edge: added after the max
        y = (act(own[None] + other) @ second.weight.t()).amax(0) + second.bias
        y = y * nmask[..., :1].to(y.dtype)  # a point with no real neighbour gets nothing
        return x + y


class Backbone(nn.Module):
    def __init__(self, c=64, layers=4, heads=4, k=8, local=True):
        super().__init__()
        self.embed = nn.Sequential(nn.Linear(3, c), nn.GELU(), nn.Linear(c, c))
        blocks = []
        for i in range(layers):
            blocks.append(Attention(c, heads) if (i % 2 == 0 or not local) else LocalAggregation(c, k))
        self.blocks = nn.ModuleList(blocks)
        self.norm = nn.LayerNorm(c)

    def forward(self, pts, mask):
        x = self.embed(pts)
        for b in self.blocks:
            x = b(x, mask)
        return self.norm(x) * mask[..., None]


def masked_pool(x, mask):
    m = mask[..., None]
    mean = (x * m).sum(1) / m.sum(1).clamp(min=1.0)
    mx = (x + (1.0 - m) * NEG).max(1).values
    return torch.cat([mean, mx], -1)


class AlignNet(nn.Module):
    """Cloud -> 3x3 matrix A approximating the body's heading rotation (not yet orthogonal)."""

    def __init__(self, c=48, layers=4, heads=4, k=8):
        super().__init__()
        self.backbone = Backbone(c, layers, heads, k)
        self.head = nn.Sequential(nn.Linear(2 * c, c), nn.GELU(), nn.Linear(c, 9))

    def forward(self, pts, mask):
        return self.head(masked_pool(self.backbone(pts, mask), mask)).reshape(-1, 3, 3)


class SegNet(nn.Module):
    """Per-point part logits (body, left hand, right hand)."""

    def __init__(self, c=48, layers=4, heads=4, k=8, classes=3):
        super().__init__()
        self.backbone = Backbone(c, layers, heads, k)
        self.head = nn.Sequential(nn.Linear(3 * c, c), nn.GELU(), nn.Linear(c, classes))

    def forward(self, pts, mask):
        x = self.backbone(pts, mask)
        g = masked_pool(x, mask)[:, None].expand(-1, x.shape[1], -1)
        return self.head(torch.cat([x, g], -1))


def _augmented(scores, null, mask):
    """(z [B, P + 1, N + 1]: scores with the dustbin row and column holding ``null``, dead
    rows at NEG; live [B, P + 1, 1]: real rows and the dustbin row; rowmask [B, P + 1])."""
    B, P, N = scores.shape
    dust_row = torch.arange(P + 1) == P
    rowmask = torch.cat([mask, torch.zeros(B, 1, dtype=mask.dtype)], 1) > 0.5  # [B, P+1]
    live = (rowmask | dust_row[None])[..., None]
    z = torch.cat([torch.cat([scores, null.expand(B, P, 1)], 2),
                   torch.cat([null.expand(B, 1, N), torch.zeros(B, 1, 1, dtype=scores.dtype)], 2)], 1)
    return torch.where(live, z, torch.full_like(z, NEG)), live, rowmask


def log_sinkhorn(scores, null, mask, iters):
    """Log-domain Sinkhorn on scores [B, P, N] augmented with a dustbin row and column
    holding the scalar ``null``. Real rows (points) end summing to 1 over the N labels +
    null; real columns (labels) sum to ~1 over the points + dustbin; the dustbin row and
    column are left free (many points may be null, many labels unseen). Padded rows stay
    at NEG. Returns the augmented log matrix [B, P + 1, N + 1].

    Alternating row/column normalisation written with potentials u (rows) and v (columns)
    so each iteration is two logsumexps; the dustbins' potentials stay 0 (unnormalised)."""
    B, P, N = scores.shape
    z, live, rowmask = _augmented(scores, null, mask)
    is_label = (torch.arange(N + 1) < N).to(z.dtype)[None, None, :]  # [1, 1, N+1]
    u = torch.zeros(B, P + 1, 1, dtype=z.dtype)
    v = torch.zeros(B, 1, N + 1, dtype=z.dtype)
    rows = rowmask[..., None].to(z.dtype)
    for _ in range(iters):
        v = -torch.logsumexp(z + u, 1, keepdim=True) * is_label
        u = -torch.logsumexp(z + v, 2, keepdim=True) * rows
    out = z + u + v
    return torch.where(live, out, torch.full_like(out, NEG))


def softmax_sinkhorn(scores, null, mask, iters):
    """log_sinkhorn's result with each normalisation a log-softmax of the whole matrix (what
    the ONNX models run: onnxruntime's ReduceLogSumExp was a third of the body network's time,
    its LogSoftmax is a vectorised kernel of its own). log_sinkhorn recomputes each potential
    from the other; here the matrix carries both: the row step is z + v - lse_j(z + v), the
    column step its transpose, with the dustbin row and column (and padding) left as they
    are. Same matrix to float32 rounding (tests/labelling/test_labelling.py). Both steps work
    along the last axis: onnxruntime's softmax kernels give a row the same bits whatever
    else is in the call (its ReduceSum and MatMul do not), so a frame's labels never depend
    on which frames share its call."""
    B, P, N = scores.shape
    z, live, rowmask = _augmented(scores, null, mask)
    rows = rowmask[..., None]  # [B, P+1, 1]
    labels = (torch.arange(N + 1) < N)[None, :, None]  # [1, N+1, 1], in the transposed matrix
    y = z
    for _ in range(iters):
        t = y.transpose(1, 2)  # [B, N+1, P+1]: the column step along the last axis
        t = torch.where(labels, torch.log_softmax(t, 2), t)
        y = t.transpose(1, 2)
        y = torch.where(rows, torch.log_softmax(y, 2), y)
    return torch.where(live, y, torch.full_like(y, NEG))


class LabelNet(nn.Module):
    """Part labeller: per-point features [B, P, C] and Sinkhorn log-probabilities
    [B, P + 1, N + 1] (last row / column: unmatched labels / null)."""

    def __init__(self, n_labels, c=96, layers=6, heads=4, k=8, iters=10, local=True):
        super().__init__()
        self.backbone = Backbone(c, layers, heads, k, local)
        self.head = nn.Linear(c, n_labels)
        self.null = nn.Parameter(torch.tensor(1.0))
        self.iters = iters

    def forward(self, pts, mask):
        f = self.backbone(pts, mask)
        # the same matrix either way: logsumexps to train (stable gradients), log-softmaxes
        # in eval mode, which is what export_onnx traces (the faster graph to run)
        sinkhorn = log_sinkhorn if self.training else softmax_sinkhorn
        z = sinkhorn(self.head(f), self.null.reshape(1, 1, 1), mask, self.iters)
        return z, f


def label_loss(z, labels, mask, n_labels, w_null=0.5):
    """Weighted NLL of the augmented matrix. labels [B, P] long: 0..N-1 marker, -1 ghost,
    -2 padding. Ground truth: a point's row at its label (ghost: null column), and the
    dustbin row at every label that no point carries. Null entries weigh ``w_null``."""
    B, P1, N1 = z.shape
    P, N = P1 - 1, N1 - 1
    real = mask > 0.5
    tgt = torch.where(labels >= 0, labels, torch.full_like(labels, N)).clamp(max=N)
    row_ll = z[:, :P].gather(2, tgt[..., None])[..., 0]
    row_w = torch.where(labels >= 0, torch.ones_like(row_ll), torch.full_like(row_ll, w_null)) * real
    present = torch.zeros(B, N + 1, dtype=z.dtype)
    present.scatter_(1, torch.where(labels >= 0, labels, torch.full_like(labels, N)), 1.0)
    missing = 1.0 - present[:, :N]
    col_ll = z[:, P, :N]
    num = -(row_ll * row_w).sum() - (col_ll * missing).sum() * w_null
    den = row_w.sum() + missing.sum() * w_null
    return num / den.clamp(min=1.0)


def align_loss(a, r, lam=0.1):
    eye = torch.eye(3, dtype=a.dtype)[None]
    return ((a - r) ** 2).sum((1, 2)).sqrt().mean() + lam * ((eye - a @ a.transpose(1, 2)) ** 2).sum((1, 2)).sqrt().mean()
