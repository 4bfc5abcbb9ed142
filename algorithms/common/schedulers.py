"""DDPM training/sampling and DDIM sampling, written from the papers (no diffusers).

Notation (Ho et al. 2020): ``alphas_cumprod[t] = ᾱ_t = Π_{s≤t} (1 − β_s)``, and the forward process is
``q(x_t | x_0) = N(√ᾱ_t x_0, (1 − ᾱ_t) I)``. The model predicts ε (``prediction="epsilon"``) or x_0
(``prediction="sample"``). Diffusion Policy uses 100 training steps with the ``squaredcos_cap_v2``
schedule (Nichol & Dhariwal 2021), ε-prediction and x_0 clipped to ±1 (actions are min–max
normalized to [−1, 1], so a clipped x_0 is always a legal action).

Every function takes the noise it needs (or a ``torch.Generator``) from the caller, so sampling is
reproducible from a seed.
"""
from __future__ import annotations

import math

import torch

from vitacbullet.errors import VitacError, check_choice

BETA_SCHEDULES = ("squaredcos_cap_v2", "linear")
PREDICTIONS = ("epsilon", "sample")


def cosine_betas(num_steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """β_t of the cosine schedule: ᾱ(s) = cos²((s + 0.008)/1.008 · π/2), β_t = 1 − ᾱ((t+1)/T)/ᾱ(t/T), capped."""
    def alpha_bar(s: float) -> float:
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2
    betas = [min(1 - alpha_bar((i + 1) / num_steps) / alpha_bar(i / num_steps), max_beta) for i in range(num_steps)]
    return torch.tensor(betas, dtype=torch.float64)


class NoiseSchedule:
    """The forward process and the two reverse samplers over one β schedule.

    Tensors are float64 on the CPU (exact closed forms); per-call results are cast to the input's
    dtype and device.
    """

    def __init__(self, num_train_steps: int = 100, beta_schedule: str = "squaredcos_cap_v2",
                 beta_start: float = 1e-4, beta_end: float = 2e-2, prediction: str = "epsilon",
                 clip_sample: bool = True, clip_range: float = 1.0):
        check_choice("beta_schedule", beta_schedule, BETA_SCHEDULES)
        check_choice("prediction", prediction, PREDICTIONS)
        if num_train_steps < 1:
            raise VitacError(f"num_train_steps must be >= 1, got {num_train_steps}; use e.g. 100")
        self.num_train_steps = num_train_steps
        self.prediction, self.clip_sample, self.clip_range = prediction, clip_sample, clip_range
        if beta_schedule == "squaredcos_cap_v2":
            self.betas = cosine_betas(num_train_steps)
        else:
            self.betas = torch.linspace(beta_start, beta_end, num_train_steps, dtype=torch.float64)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, 0)

    # ---- forward process -------------------------------------------------------------------
    def _abar(self, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """ᾱ_t for a (B,) tensor of steps, shaped to broadcast against ``like`` (B, ...)."""
        a = self.alphas_cumprod.to(like.device)[t.to(like.device).long()].to(like.dtype)
        return a.reshape(-1, *([1] * (like.dim() - 1)))

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Sample of q(x_t | x_0) given the standard-normal ``noise``: √ᾱ_t x_0 + √(1−ᾱ_t) ε."""
        a = self._abar(t, x0)
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def training_target(self, x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        return noise if self.prediction == "epsilon" else x0

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None,
                         device=None) -> torch.Tensor:
        return torch.randint(0, self.num_train_steps, (batch,), generator=generator, device=device)

    # ---- shared reverse-step pieces --------------------------------------------------------
    def _x0_and_eps(self, model_out: torch.Tensor, t: int, x_t: torch.Tensor):
        """x̂_0 (clipped if configured) and the ε consistent with it, from the model output at step t."""
        a = float(self.alphas_cumprod[t])
        if self.prediction == "epsilon":
            x0 = (x_t - math.sqrt(1 - a) * model_out) / math.sqrt(a)
        else:
            x0 = model_out
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_range, self.clip_range)
        # Recompute ε from the clipped x̂_0 so the DDIM update stays on one consistent trajectory.
        eps = (x_t - math.sqrt(a) * x0) / math.sqrt(1 - a)
        return x0, eps

    # ---- DDPM (ancestral sampling, "fixed_small" posterior variance) -----------------------
    def ddpm_timesteps(self) -> list[int]:
        return list(range(self.num_train_steps - 1, -1, -1))

    def ddpm_posterior(self, x0: torch.Tensor, t: int, x_t: torch.Tensor):
        """Mean and variance of q(x_{t−1} | x_t, x_0) (Ho et al. eq. 6–7)."""
        a_t = float(self.alphas_cumprod[t])
        a_prev = float(self.alphas_cumprod[t - 1]) if t > 0 else 1.0
        beta_t = float(self.betas[t])
        c0 = math.sqrt(a_prev) * beta_t / (1 - a_t)
        ct = math.sqrt(float(self.alphas[t])) * (1 - a_prev) / (1 - a_t)
        var = (1 - a_prev) / (1 - a_t) * beta_t
        return c0 * x0 + ct * x_t, max(var, 1e-20)

    def ddpm_step(self, model_out: torch.Tensor, t: int, x_t: torch.Tensor,
                  generator: torch.Generator | None = None) -> torch.Tensor:
        x0, _ = self._x0_and_eps(model_out, t, x_t)
        mean, var = self.ddpm_posterior(x0, t, x_t)
        if t == 0:
            return mean
        z = torch.randn(x_t.shape, generator=generator, device=x_t.device, dtype=x_t.dtype)
        return mean + math.sqrt(var) * z

    # ---- DDIM (Song et al. 2021) -----------------------------------------------------------
    def ddim_timesteps(self, num_inference_steps: int) -> list[int]:
        """Evenly spaced steps T/n·k, k = n−1 … 0 ("leading" spacing, as the reference uses)."""
        if not 1 <= num_inference_steps <= self.num_train_steps:
            raise VitacError(f"num_inference_steps must be in 1..{self.num_train_steps}, got "
                             f"{num_inference_steps}; use e.g. 10")
        ratio = self.num_train_steps // num_inference_steps
        return [k * ratio for k in range(num_inference_steps - 1, -1, -1)]

    def ddim_step(self, model_out: torch.Tensor, t: int, t_prev: int, x_t: torch.Tensor, eta: float = 0.0,
                  generator: torch.Generator | None = None) -> torch.Tensor:
        """x_{t_prev} = √ᾱ_prev x̂_0 + √(1−ᾱ_prev−σ²) ε̂ + σ z; eta=0 is deterministic. t_prev < 0 means ᾱ=1."""
        x0, eps = self._x0_and_eps(model_out, t, x_t)
        a_t = float(self.alphas_cumprod[t])
        a_prev = float(self.alphas_cumprod[t_prev]) if t_prev >= 0 else 1.0
        sigma = eta * math.sqrt((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev))
        out = math.sqrt(a_prev) * x0 + math.sqrt(max(1 - a_prev - sigma ** 2, 0.0)) * eps
        if sigma > 0:
            out = out + sigma * torch.randn(x_t.shape, generator=generator, device=x_t.device, dtype=x_t.dtype)
        return out

    # ---- full sampling loop ----------------------------------------------------------------
    def sample(self, denoise, x_T: torch.Tensor, sampler: str = "ddim", num_inference_steps: int = 10,
               eta: float = 0.0, generator: torch.Generator | None = None) -> torch.Tensor:
        """Run the reverse process from ``x_T``; ``denoise(x_t, t_tensor)`` returns the model output."""
        check_choice("sampler", sampler, ("ddim", "ddpm"))
        x = x_T
        b = x.shape[0]
        if sampler == "ddpm":
            for t in self.ddpm_timesteps():
                tt = torch.full((b,), t, dtype=torch.long, device=x.device)
                x = self.ddpm_step(denoise(x, tt), t, x, generator)
            return x
        steps = self.ddim_timesteps(num_inference_steps)
        for i, t in enumerate(steps):
            t_prev = steps[i + 1] if i + 1 < len(steps) else -1
            tt = torch.full((b,), t, dtype=torch.long, device=x.device)
            x = self.ddim_step(denoise(x, tt), t, t_prev, x, eta, generator)
        return x
