"""The PROXY OC training step shared by the benchmarks (a stand-in until the models issue lands).

An AlexNet-style CNN on a ``(windows * frames, in_ch, px, px)`` input (paper: 50 windows x 20
frames, 4 stacked 64 px grey glimpses), a fully connected encoder that concatenates the 2-d force,
2 LSTM layers (hidden 256) over the frames and a decoder to 40 outputs (20 future displacements
x 2); one step is forward, backward and Adam.
"""

from __future__ import annotations

import time

import torch
from torch import nn

WINDOWS, FRAMES, HISTORY, GLIMPSE_PX = 50, 20, 3, 64


class ProxyOC(nn.Module):
    """Stand-in for the OC model: AlexNet-style CNN -> FC(+force) -> 2 x LSTM(256) -> 40."""

    def __init__(self, in_ch: int = 4, hidden: int = 256, out: int = 40, px: int = GLIMPSE_PX):
        super().__init__()
        self.cnn = nn.Sequential(
            nn.Conv2d(in_ch, 32, 7, stride=2, padding=3), nn.ReLU(),  # px / 2
            nn.MaxPool2d(3, 2, 1),  # px / 4
            nn.Conv2d(32, 64, 5, padding=2), nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),  # px / 8
            nn.Conv2d(64, 96, 3, padding=1), nn.ReLU(),
            nn.Conv2d(96, 128, 3, padding=1), nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),  # px / 16
            nn.Flatten(),
        )
        side = -(-px // 16)
        self.encoder = nn.Sequential(nn.Linear(128 * side * side + 2, hidden), nn.ReLU())
        self.lstm = nn.LSTM(hidden, hidden, num_layers=2, batch_first=True)
        self.decoder = nn.Linear(hidden, out)

    def forward(self, glimpses, force):  # (W, T, C, G, G), (W, T, 2) -> (W, T, 40)
        n_w, n_t = glimpses.shape[:2]
        feat = self.cnn(glimpses.flatten(0, 1))  # (W * T, 128 * side^2)
        z = self.encoder(torch.cat([feat, force.flatten(0, 1)], 1)).view(n_w, n_t, -1)
        return self.decoder(self.lstm(z)[0])


def proxy_step(windows: int = WINDOWS, frames: int = FRAMES, in_ch: int = 4,
               px: int = GLIMPSE_PX):
    """One training step of the proxy model, as a closure ``step(x=None, force=None)``: on the
    given batch ``(windows, frames, in_ch, px, px)``, or on a fixed random one."""
    torch.manual_seed(0)
    model = ProxyOC(in_ch, px=px)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x0 = torch.rand(windows, frames, in_ch, px, px)
    f0 = torch.randn(windows, frames, 2)
    target = torch.randn(windows, frames, 40)

    def step(x=None, force=None):
        opt.zero_grad(set_to_none=True)
        out = model(x0 if x is None else x, f0 if force is None else force)
        loss = nn.functional.mse_loss(out, target)
        loss.backward()
        opt.step()

    return step


def timings(fn, repeats: int) -> list[float]:
    """Seconds of ``repeats`` calls of ``fn`` after one warm-up call."""
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out
