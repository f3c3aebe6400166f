"""The eager PyTorch backend: every network call a planner makes, as public methods.

``encode(inputs, goal) -> c`` runs once per plan; the generators call
``velocity`` (flow), ``denoise`` (diffusion), ``consistency`` or ``decode``
(transformer) once per step. All take and return torch tensors (the samplers
are written in torch), under ``no_grad`` and the configured precision. The
onnxruntime backend (:class:`flowplan.export.runtime.OnnxBackend`) offers
``encode`` and ``velocity``, which is all the flow methods need.
:class:`TorchGraphBackend` runs those two as frozen TorchScript graphs;
:class:`TorchCompileBackend` the bf16 velocity step compiled by ``torch.compile``.
"""

from __future__ import annotations

import sys
import warnings

import torch

from flowplan.core.errors import FlowplanError
from flowplan.core.machine import cpu_info, native_bf16
from flowplan.model.flow import SceneNet
from flowplan.model.encoder import SceneEncoder, bf16_linear_weights
from flowplan.model.encoder import warm_up as warm_up_encoder
from flowplan.model.inputs import ENCODER_INPUTS, EncoderInputs
from flowplan.model.unet import VelocityUNet
from flowplan.model.unet_bf16 import Bf16UNet

#: "bf16-encoder": bf16 autocast for the encoder only (the U-Net at batch 1 was slower in bf16);
#: "bf16-gemm": that, and the flow U-Net's convolutions as bf16 GEMMs on weights cast (and, on the
#: CPU, reordered for oneDNN) once, channels-last (:class:`~flowplan.model.unet_bf16.Bf16UNet`)
PRECISIONS = ("fp32", "bf16", "bf16-encoder", "bf16-gemm")


class TorchBackend:
    """Eager PyTorch on any :class:`~flowplan.model.flow.SceneNet`.

    ``precision="bf16"`` runs the networks under bfloat16 autocast (CPUs with
    AVX512-BF16/AMX, or GPUs); ``"bf16-encoder"`` the encoder only. Measured
    speed-ups are in docs/planner.md. ``device``: where the networks run (the
    sampler follows; the QP stays on the CPU).
    """

    name = "torch"

    def __init__(self, net: SceneNet, threads: int | None = None, *, precision: str = "fp32", device: str = "cpu"):
        if precision not in PRECISIONS:
            raise FlowplanError(f"precision {precision!r}: one of {', '.join(PRECISIONS)}")
        if threads:
            torch.set_num_threads(threads)
        self.device = torch.device(device)
        if precision != "fp32" and self.device.type == "cpu" and not native_bf16():
            warnings.warn(f"precision {precision}: this CPU ({cpu_info()['model']}) has no native bf16 (AMX or "
                          "AVX512-BF16), where bf16 matmuls run hundreds of times slower than fp32; "
                          "--precision auto picks fp32 here", RuntimeWarning, stacklevel=2)
        self.net = net.to(self.device).eval()
        self.family = net.method
        self.precision = precision
        #: what the encoder calls run: the network's encoder, or under a bf16 precision a copy with its
        #: linear weights cast to bf16 once (bit for bit what autocast computes, without its casts)
        self.encoder_net = getattr(self.net, "encoder", None)
        if isinstance(self.encoder_net, SceneEncoder) and self.encoder_net.cfg.attention == "knn":
            warm_up_encoder()  # its compiled neighbour search, before the first plan
        if precision != "fp32" and isinstance(self.encoder_net, SceneEncoder):
            self.encoder_net = bf16_linear_weights(self.encoder_net)
        #: what ``velocity`` calls: the network, or with "bf16-gemm" its U-Net with bf16 convolutions
        self.velocity_net = self.net
        if precision == "bf16-gemm":
            if not (hasattr(net, "velocity") and isinstance(getattr(net, "unet", None), VelocityUNet)):
                raise FlowplanError("precision bf16-gemm casts a flow network's U-Net: this network has none")
            self.velocity_net = _Bf16Velocity(net.unet)

    def autocast(self, encoder: bool = False):
        """The precision context of a network call (``encoder``: of the scene encoder)."""
        on = self.precision == "bf16" or (encoder and self.precision in ("bf16-encoder", "bf16-gemm"))
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=on)

    def _need(self, what: str):
        fn = getattr(self.net, what, None)
        if fn is None:
            raise FlowplanError(f"a {self.family} network has no {what}()")
        return fn

    @torch.no_grad()
    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        """c (B, C): the context vector of the scene and goal."""
        with self.autocast(encoder=True):
            c, _, _ = self.encoder_net(inputs.to(self.device), goal.to(self.device))
        return c.float()

    @property
    def needs_warm_up(self) -> bool:
        """True while a first plan would pay a one-time cost (a graph backend's traces)."""
        return False

    def precompile(self, shape: tuple[int, ...]) -> None:
        """Compile what a plan with noise of ``shape`` runs (the torch-compile backend); else nothing."""

    @torch.no_grad()
    def encode_tokens(self, inputs: EncoderInputs, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(tokens (B, N, d), valid (B, N)) after the encoder's transformer layers."""
        with self.autocast(encoder=True):
            _, tokens, valid = self.encoder_net(inputs.to(self.device), goal.to(self.device))
        return tokens.float(), valid

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        """(v like z, log_sigma (B,)) of the flow network, normalised units, flow time t (B,)."""
        self._need("velocity")
        with self.autocast():
            v, log_sigma = self.velocity_net.velocity(z.to(self.device), t.to(self.device), c)
        return v.float(), log_sigma.float()

    @torch.no_grad()
    def denoise(self, x: torch.Tensor, tau: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x0_hat of the diffusion network at diffusion time tau (B,)."""
        fn = self._need("denoise")
        with self.autocast():
            return fn(x, tau, c).float()

    @torch.no_grad()
    def consistency(self, x: torch.Tensor, sigma: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x0_hat of the consistency function at noise level sigma (B,)."""
        fn = self._need("consistency_fn")
        with self.autocast():
            return fn(x, sigma.double(), c).float()

    @torch.no_grad()
    def decode(self, tokens: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(modes (B, K, 1 + N_o, Tf, 4) normalised, scores (B, K)) of the transformer decoder."""
        fn = self._need("decode")
        with self.autocast():
            traj, scores = fn(tokens, valid)
        return traj.float(), scores.float()


class _EncoderGraph(torch.nn.Module):
    """The encoder with flat tensor inputs (a trace takes tensors, not a dataclass)."""

    def __init__(self, encoder: torch.nn.Module):
        super().__init__()
        self.encoder = encoder

    def forward(self, goal: torch.Tensor, *tensors: torch.Tensor) -> torch.Tensor:
        c, _, _ = self.encoder(EncoderInputs(**dict(zip(ENCODER_INPUTS, tensors))), goal)
        return c


class _Bf16Velocity(torch.nn.Module):
    """The velocity of a flow network whose U-Net's convolutions run in bf16 (a copy,
    :class:`~flowplan.model.unet_bf16.Bf16UNet`; the network's own U-Net stays fp32)."""

    def __init__(self, unet: VelocityUNet):
        super().__init__()
        self.unet = Bf16UNet(unet)

    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        return self.unet(z, t, c)


class _VelocityGraph(torch.nn.Module):
    def __init__(self, net: SceneNet):
        super().__init__()
        self.net = net

    def forward(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        return self.net.velocity(z, t, c)


class TorchGraphBackend(TorchBackend):
    """:class:`TorchBackend` whose two per-plan networks of the flow methods -- the scene encoder
    and the velocity step -- run as TorchScript graphs: traced on the first call of each input
    shape, frozen (weights folded in as constants) and passed through
    ``torch.jit.optimize_for_inference`` (oneDNN fuses convolutions and linear layers with their
    activations). Same weights and arithmetic as eager fp32: outputs agree to ~1e-6
    (tests/planner/test_online.py). At batch 1 on two cores the velocity step of cpu-small took
    2.1 ms against 3.1 ms eager (docs/planner.md); tracing costs ~0.2 s per shape, once.
    ``precision="bf16-encoder"`` keeps the encoder eager under bf16 autocast (AMX: the paper
    preset's encoder 2.4x faster) and the velocity graph fp32; ``"bf16-gemm"`` runs both eagerly
    (the U-Net as :class:`~flowplan.model.unet_bf16.Bf16UNet`). Everything else (the other
    families' networks) runs eagerly."""

    name = "torch-graph"

    def __init__(self, net: SceneNet, threads: int | None = None, *, precision: str = "fp32", device: str = "cpu"):
        if precision not in ("fp32", "bf16-encoder", "bf16-gemm"):
            raise FlowplanError("the torch-graph backend runs fp32 graphs, with the encoder optionally eager under "
                                "bf16 autocast (--precision bf16-encoder) and the U-Net's convolutions as bf16 GEMMs "
                                "(bf16-gemm); full bf16: --backend torch --precision bf16")
        super().__init__(net, threads, precision=precision, device=device)
        self._graphs: dict[tuple, torch.jit.ScriptModule] = {}

    @property
    def needs_warm_up(self) -> bool:
        return not self._graphs

    @staticmethod
    def _key(kind: str, args: tuple) -> tuple:
        """A graph is traced per network and per input shapes and dtypes."""
        return (kind, *((tuple(a.shape), a.dtype) for a in args))

    def _graph(self, kind: str, module: torch.nn.Module, args: tuple) -> torch.jit.ScriptModule:
        key = self._key(kind, args)
        g = self._graphs.get(key)
        if g is None:
            with torch.no_grad(), warnings.catch_warnings():
                # shape-dependent branches (the U-Net's padding) are constants of a trace; a graph is
                # traced per input shape, so they hold for every input it runs on. TorchScript is
                # deprecated in PyTorch 2.1x but still the fastest here (torch.compile matched the
                # velocity step after a ~30 s compile and was slower on the encoder); where it is
                # gone, torch.compile takes its place.
                warnings.simplefilter("ignore", DeprecationWarning)
                if hasattr(torch.jit, "trace") and hasattr(torch.jit, "freeze"):
                    warnings.simplefilter("ignore", torch.jit.TracerWarning)
                    traced = torch.jit.trace(module.eval(), args, check_trace=False)
                    g = torch.jit.optimize_for_inference(torch.jit.freeze(traced))
                else:  # pragma: no cover - a PyTorch without TorchScript
                    g = torch.compile(module.eval(), dynamic=False)
            self._graphs[key] = g
        return g

    @torch.no_grad()
    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        if self.precision != "fp32":  # a trace drops autocast's bf16 kernels: eager is faster here
            return super().encode(inputs, goal)
        inputs = inputs.to(self.device)
        tensors = tuple(getattr(inputs, k) for k in ENCODER_INPUTS)
        args = (goal.to(self.device), *tensors)
        return self._graph("encoder", _EncoderGraph(self.net.encoder), args)(*args).float()

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        self._need("velocity")
        if self.precision == "bf16-gemm":  # oneDNN's reordered weights do not trace: Bf16UNet runs eagerly
            return super().velocity(z, t, c)
        args = (z.to(self.device).contiguous(), t.to(self.device).contiguous(), c.contiguous())
        module = _VelocityGraph(self.velocity_net)
        if self._key("velocity", args) not in self._graphs:
            # the adaptive sampler drops finished samples: batches K, then fewer; trace every size
            # below too, now, so no later step of this or the next plan pays for a trace
            for b in range(1, len(z)):
                self._graph("velocity", module, tuple(a[:b] for a in args))
        v, log_sigma = self._graph("velocity", module, args)(*args)
        return v.float(), log_sigma.float()


class TorchCompileBackend(TorchBackend):
    """:class:`TorchBackend` at ``precision="bf16-gemm"`` (the only one it takes) whose flow
    velocity step is :class:`~flowplan.model.unet_bf16.Bf16UNet` compiled by ``torch.compile``
    (inductor, with its weights frozen into the graph and reordered for oneDNN by the compiler,
    and the elementwise passes between the GEMMs fused): the paper U-Net's call at K = 1 took
    7.4 ms against 12.8 eager (docs/planner.md). The encoder runs as under ``bf16-gemm``.

    It compiles twice, on first use: for a batch of one sample (an online drive's K = 1) and
    once for every batch of two or more (the batch dimension marked dynamic: the adaptive
    sampler drops finished samples, so K = 6 meets six sizes) -- 10-40 s each on two cores
    (inductor keeps what it can on disk for later processes). The batch-dynamic graph was as
    fast as one compiled per size (K = 2, 3, 6, interleaved). :meth:`precompile`
    (``ScenePlanner.warm_up``, which ``flowplan drive`` calls) compiles both before the first
    plan. Where the compiler fails (no C++ compiler, an unsupported PyTorch), one warning says
    why and the eager U-Net runs instead."""

    name = "torch-compile"

    def __init__(self, net: SceneNet, threads: int | None = None, *, precision: str = "bf16-gemm",
                 device: str = "cpu"):
        if precision != "bf16-gemm":
            raise FlowplanError("the torch-compile backend compiles the bf16 U-Net: use --precision bf16-gemm "
                                f"(or leave it out; got {precision!r})")
        super().__init__(net, threads, precision=precision, device=device)
        unet = Bf16UNet(net.unet, packed=False)
        # shapes static but for the batch, which velocity() marks dynamic from 2 samples on
        self._compiled = torch.compile(unet, options={"freezing": True})
        #: the graphs compiled: (1, *z.shape[1:]) for one sample, (2, ...) for two or more
        self._sizes: set[tuple[int, ...]] = set()
        self._failed: str | None = None

    def precompile(self, shape: tuple[int, ...]) -> None:
        """Compile the velocity step for z of ``shape`` (K, S, L, D): for one sample and, where
        K > 1, for batches of two or more, on zero inputs (:meth:`ScenePlanner.warm_up`)."""
        context = self.net.encoder.cfg.context_dim
        for b in sorted({1, shape[0]}):
            if self._failed is None:
                self.velocity(torch.zeros(b, *shape[1:]), torch.full((b,), 0.5), torch.zeros(b, context))

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        self._need("velocity")
        if self._failed is None:
            args = (z.to(self.device).contiguous(), t.to(self.device).contiguous(), c.contiguous())
            size = (min(args[0].shape[0], 2), *args[0].shape[1:])
            if size[0] > 1:
                for a in args:  # one graph for every batch of two or more, not one per size
                    torch._dynamo.mark_dynamic(a, 0)
            if size not in self._sizes:
                which = "a batch of 1" if size[0] == 1 else "batches of 2 or more"
                print(f"torch-compile: compiling the velocity step for {which} (once)", file=sys.stderr, flush=True)
            try:
                v, log_sigma = self._compiled(*args)
            except Exception as e:  # noqa: BLE001 - any compiler failure: run eagerly, say so once
                self._failed = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                warnings.warn(f"torch-compile could not compile the velocity step ({self._failed}); "
                              "running it eagerly (as --backend torch --precision bf16-gemm)", RuntimeWarning,
                              stacklevel=2)
            else:
                self._sizes.add(size)
                return v.float(), log_sigma.float()
        return super().velocity(z, t, c)
