"""GtGNet: parameter count, equivalence with PyG SAGEConv(max), masking, checkpoints, a tiny overfit run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gtg_data.loader import densify, to_pyg_batch, to_torch
from gtg_data.model import (
    CheckpointError,
    Ensemble,
    GtGNet,
    GtGNetConfig,
    load_ensemble,
    load_model,
    save_checkpoint,
)
from gtg_data.model.net import DenseSAGEMax
from gtg_data.testing.graphs import random_csr, torch_single_thread


@pytest.fixture(autouse=True)
def _one_thread():
    with torch_single_thread():
        yield

def _batch(n=12, seed=0, **kw):
    return to_torch(densify(random_csr(n, seed, **kw), max_nodes=140))


def test_parameter_count_matches_paper():
    m = GtGNet()
    assert m.num_parameters() == 114_279  # "0.11 M" per model
    assert round(Ensemble([GtGNet() for _ in range(5)]).num_parameters() / 1e6, 2) == 0.57  # paper: 0.57 M


def test_sage_layer_equals_pyg_sageconv():
    pyg = pytest.importorskip("torch_geometric.nn")
    torch.manual_seed(0)
    b = _batch(6, seed=1)
    d = 16
    h = torch.randn(6, 140, d, requires_grad=True)
    ours = DenseSAGEMax(d, d)
    ref = pyg.SAGEConv(d, d, aggr="max")
    ref.load_state_dict(ours.state_dict())  # same parameter names: lin_l (with bias), lin_r (no bias)
    out = ours(h, b["nbr"])
    pb = to_pyg_batch({**b, "x": h.detach()})
    hr = h.detach().reshape(-1, d)[b["mask"].reshape(-1)].requires_grad_(True)
    out_ref = ref(hr, pb.edge_index)
    torch.testing.assert_close(out[b["mask"]], out_ref, rtol=0, atol=1e-6)
    out[b["mask"]].sum().backward()
    out_ref.sum().backward()
    torch.testing.assert_close(h.grad[b["mask"]], hr.grad, rtol=1e-5, atol=1e-6)


def test_whole_model_equals_pyg_model_forward_and_backward():
    pytest.importorskip("torch_geometric")
    from gtg_data.model.pyg import PygGtGNet

    torch.manual_seed(1)
    m = GtGNet()
    ref = PygGtGNet(m)
    b = _batch(16, seed=2)
    pb = to_pyg_batch(b)
    m.train()
    out = m(b["x"], b["nbr"], b["mask"])
    m.zero_grad()
    out.square().sum().backward()
    g1 = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    out_ref = ref(pb.x, pb.edge_index, pb.batch, 16)
    out_ref.square().sum().backward()
    g2 = [p.grad.clone() for p in m.parameters()]
    torch.testing.assert_close(out, out_ref, rtol=1e-5, atol=1e-5)
    # float32 summation order differs; biases feeding a BN have ~0 true gradient, so compare on the global scale
    scale = max(g.abs().max().item() for g in g1)
    for a, c in zip(g1, g2):
        torch.testing.assert_close(a, c, rtol=1e-4, atol=2e-6 * scale)


def test_padding_changes_nothing():
    torch.manual_seed(2)
    m = GtGNet()
    b = _batch(10, seed=3)
    x2 = b["x"].clone()
    x2[~b["mask"]] = torch.randn(int((~b["mask"]).sum()), 5) * 100
    nbr2 = b["nbr"].clone()
    nbr2[~b["mask"]] = 0
    for mode in (True, False):
        m.train(mode)
        torch.testing.assert_close(m(b["x"], b["nbr"], b["mask"]), m(x2, nbr2, b["mask"]))
    # the same graphs padded to a larger node budget score identically
    m.eval()
    big = to_torch(densify(random_csr(10, 3), max_nodes=160))
    torch.testing.assert_close(m(b["x"], b["nbr"], b["mask"]), m(big["x"], big["nbr"], big["mask"]))


def test_graph_score_depends_on_graph_only():
    m = GtGNet().eval()
    b = _batch(8, seed=4)
    full = m(b["x"], b["nbr"], b["mask"])
    part = m(b["x"][2:5], b["nbr"][2:5], b["mask"][2:5])
    torch.testing.assert_close(full[2:5], part)


def test_tiny_overfit_drives_mse_down():
    torch.manual_seed(3)
    b = _batch(48, seed=5, max_nodes=40)
    y = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, 48).astype(np.float32))
    m = GtGNet(GtGNetConfig(hidden=32))
    opt = torch.optim.Adam(m.parameters(), lr=0.01)
    losses = []
    for _ in range(100):
        opt.zero_grad()
        loss = torch.nn.functional.mse_loss(m(b["x"], b["nbr"], b["mask"]), y)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.01 * losses[0]
    m.eval()  # BN running statistics have caught up: the eval-mode fit is good too
    with torch.no_grad():
        final = torch.nn.functional.mse_loss(m(b["x"], b["nbr"], b["mask"]), y).item()
    assert final < 0.1 * losses[0]


def test_ensemble_is_mean_of_members():
    torch.manual_seed(4)
    models = [GtGNet().eval() for _ in range(3)]
    e = Ensemble(models).eval()
    b = _batch(5, seed=6)
    members = torch.stack([mm(b["x"], b["nbr"], b["mask"]) for mm in models])
    torch.testing.assert_close(e(b["x"], b["nbr"], b["mask"]), members.mean(0))


def test_checkpoint_roundtrip_and_mismatches(tmp_path):
    torch.manual_seed(5)
    m = GtGNet().eval()
    save_checkpoint(tmp_path / "a.pt", m, epoch=3)
    m2 = load_model(tmp_path / "a.pt")
    b = _batch(4, seed=7)
    torch.testing.assert_close(m(b["x"], b["nbr"], b["mask"]), m2(b["x"], b["nbr"], b["mask"]))
    small = GtGNet(GtGNetConfig(hidden=32))
    save_checkpoint(tmp_path / "b.pt", small)
    with pytest.raises(CheckpointError, match="hidden: checkpoint 32 vs expected 71"):
        load_ensemble([tmp_path / "a.pt", tmp_path / "b.pt"])
    blob = torch.load(tmp_path / "a.pt", weights_only=True)
    blob["version"] = 99
    torch.save(blob, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="format version 99"):
        load_model(tmp_path / "c.pt")
    blob["version"] = 1
    blob["arch"] = {**blob["arch"], "name": "PointNetGPD"}
    torch.save(blob, tmp_path / "d.pt")
    with pytest.raises(CheckpointError, match="PointNetGPD"):
        load_model(tmp_path / "d.pt")
    torch.save({"state_dict": m.state_dict()}, tmp_path / "e.pt")
    with pytest.raises(CheckpointError, match="format None"):
        load_model(tmp_path / "e.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_model(tmp_path / "missing.pt")


def test_graph_without_nodes_scores_finite_and_leaves_others_unchanged():
    """Empty graphs (candidates with no scene point nearby) happen in real stores: they must not poison a batch."""
    import torch

    from gtg_data.model import GtGNet

    torch.manual_seed(0)
    model = GtGNet().eval()
    x = torch.randn(3, 140, 5)
    nbr = torch.randint(0, 10, (3, 140, 5))
    mask = torch.zeros(3, 140, dtype=torch.bool)
    mask[0, :10] = True
    mask[2, :20] = True
    out = model(x, nbr, mask)
    assert torch.isfinite(out).all()
    alone = model(x[[0, 2]], nbr[[0, 2]], mask[[0, 2]])
    assert torch.allclose(out[[0, 2]], alone, atol=1e-6)
    model.train()
    loss = model(x, nbr, mask).pow(2).mean()
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


@pytest.mark.parametrize("relu_last", [False, True])
def test_fused_ensemble_equals_ensemble(relu_last):
    from gtg_data.model import FusedEnsemble

    torch.manual_seed(3)
    cfg = GtGNetConfig(hidden=12, predictor=(16, 8), relu_after_last_conv=relu_last)
    models = [GtGNet(cfg) for _ in range(3)]
    for i, m in enumerate(models):  # non-trivial BatchNorm statistics and affine parameters
        m.train()
        with torch.no_grad():
            for bn in [*m.enc_bn, *m.pred_bn]:
                bn.weight.uniform_(0.5, 1.5)
                bn.bias.uniform_(-0.2, 0.2)
            b = _batch(40, seed=10 + i)
            m(b["x"], b["nbr"], b["mask"])
    ens = Ensemble(models).eval()
    fused = FusedEnsemble(ens)
    b = _batch(25, seed=4, min_nodes=3, max_nodes=140)
    b["mask"][7] = False  # a graph without nodes
    b["x"][7] = 0
    with torch.no_grad():
        want = ens.members(b["x"], b["nbr"], b["mask"])
    got = fused.members(b["x"], b["nbr"], b["mask"])
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    scores = fused.score_batches([{k: v[:10] for k, v in b.items()}, {k: v[10:] for k, v in b.items()}])
    torch.testing.assert_close(scores, want.mean(0), rtol=1e-5, atol=1e-5)
    assert not any(p.requires_grad for p in fused.parameters())


def test_max_kernels_equal_their_references():
    from gtg_data.model.maxops import (
        _gather_max_arg,
        _segment_max_arg,
        gather_max_arg_reference,
        segment_max_arg_reference,
    )

    rng = np.random.default_rng(0)
    h = rng.normal(size=(300, 17)).astype(np.float32)
    idx = rng.integers(0, 300, (300, 5)).astype(np.int64)
    out, arg = np.empty((300, 17), np.float32), np.empty((300, 17), np.int32)
    _gather_max_arg(h, idx, out, arg)
    ref_out, ref_arg = gather_max_arg_reference(h, idx)
    np.testing.assert_array_equal(out, ref_out)
    np.testing.assert_array_equal(arg, ref_arg)
    ptr = np.array([0, 40, 40, 170, 300], np.int64)  # graph 1 has no nodes
    out, arg = np.empty((4, 17), np.float32), np.empty((4, 17), np.int32)
    _segment_max_arg(h, ptr, out, arg)
    ref_out, ref_arg = segment_max_arg_reference(h, ptr)
    np.testing.assert_array_equal(out, ref_out)
    np.testing.assert_array_equal(arg, ref_arg)


def _torch_path_grads(m, b, monkeypatch):
    """Outputs and gradients of GtGNet through the torch reductions (the form CUDA runs)."""
    import gtg_data.model.net as net

    m.zero_grad()

    def torch_agg(flat, idx):  # the torch form: gathers + a differentiable (M, C) gather
        with torch.no_grad():
            vals = flat[idx]  # (M, k, C)
            j = vals.argmax(dim=1)
        return flat.gather(0, idx.gather(1, j))

    with monkeypatch.context() as mp:
        mp.setattr(net.DenseSAGEMax, "aggregate_max", staticmethod(torch_agg))
        h, pos = m.node_embeddings_flat(b["x"], b["nbr"], b["mask"])
        grid = h.new_full((b["mask"].numel(), h.shape[-1]), float("-inf")).index_copy(0, pos, h)
        g = grid.reshape(*b["mask"].shape, -1).amax(dim=1)
        g = torch.where(b["mask"].any(dim=1, keepdim=True), g, torch.zeros_like(g))
        for lin, bn in zip(m.pred_lin, m.pred_bn):
            g = torch.relu(bn(lin(g)))
        out = m.pred_out(g).squeeze(-1)
    out.square().sum().backward()
    return out.detach(), [p.grad.clone() for p in m.parameters()]


def test_cpu_training_kernels_give_the_torch_outputs_and_gradients(monkeypatch):
    torch.manual_seed(3)
    m = GtGNet().train()
    b = _batch(12, seed=5)
    b["mask"][4] = False  # a graph without nodes pools to zeros in both forms
    ref_out, ref_grads = _torch_path_grads(m, b, monkeypatch)
    m.zero_grad()
    out = m(b["x"], b["nbr"], b["mask"])
    out.square().sum().backward()
    torch.testing.assert_close(out.detach(), ref_out, rtol=1e-5, atol=1e-6)
    scale = max(g.abs().max().item() for g in ref_grads)
    for p, r in zip(m.parameters(), ref_grads):
        torch.testing.assert_close(p.grad, r, rtol=1e-4, atol=1e-6 * scale)


@pytest.mark.cuda
def test_cuda_training_step_equals_cpu():
    torch.manual_seed(4)
    cpu = GtGNet().train()
    gpu = GtGNet().train()
    gpu.load_state_dict(cpu.state_dict())
    gpu = gpu.cuda()
    b = _batch(16, seed=6)
    y = torch.rand(16)
    losses = []
    for model, dev in ((cpu, "cpu"), (gpu, "cuda")):
        opt = torch.optim.Adam(model.parameters(), lr=0.01)
        loss = torch.nn.functional.mse_loss(model(b["x"].to(dev), b["nbr"].to(dev), b["mask"].to(dev)), y.to(dev))
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[0] == pytest.approx(losses[1], rel=1e-4)
    for p, q in zip(cpu.parameters(), gpu.parameters()):
        torch.testing.assert_close(p, q.cpu(), rtol=1e-4, atol=1e-5)
