"""The yardstick for ``bench_train.py``: VDN written the usual way, one run at a time.

One ``torch.nn`` module per agent, a deque replay memory, a forward pass per env step,
the paper's protocol (10 updates of 32 transitions per episode). It is what a typical
research script does; the batched trainer must beat it by a wide margin. The algorithm's readable
specification, which the trainer is tested against update by update, is ``gvdn.reference``.
"""

from __future__ import annotations

import collections
import random

import numpy as np
import torch
from torch import nn

from gvdn import RelationalNetwork, Switch


class NaiveVDN:
    def __init__(self, network: RelationalNetwork, *, seed: int = 0, hidden: int = 128, lr: float = 1e-3,
                 gamma: float = 0.99, buffer_size: int = 50_000, batch_size: int = 32, updates: int = 10) -> None:
        torch.manual_seed(seed)
        random.seed(seed)
        self.env = Switch(n_agents=network.n_agents)
        self.n = network.n_agents
        d = self.env.observation_space.shape[1]
        self.q = nn.ModuleList(nn.Sequential(nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                             nn.Linear(hidden, 5)) for _ in range(self.n))
        self.q_target = nn.ModuleList(nn.Sequential(nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                                    nn.ReLU(), nn.Linear(hidden, 5)) for _ in range(self.n))
        self.q_target.load_state_dict(self.q.state_dict())
        self.opt = torch.optim.Adam(self.q.parameters(), lr=lr)
        self.memory: collections.deque = collections.deque(maxlen=buffer_size)
        self.c = torch.tensor(network.team_weights, dtype=torch.float32)
        self.gamma, self.batch_size, self.updates = gamma, batch_size, updates

    def episode(self, epsilon: float) -> np.ndarray:
        obs, _ = self.env.reset()
        done, total = False, np.zeros(self.n)
        while not done:
            with torch.no_grad():
                x = torch.tensor(obs)
                actions = [int(self.q[i](x[i]).argmax()) if random.random() >= epsilon else random.randrange(5)
                           for i in range(self.n)]
            nxt, r, term, trunc, _ = self.env.step(actions)
            done = bool((term | trunc).all())
            self.memory.append((obs, actions, r, nxt, done))
            obs, total = nxt, total + r
        for _ in range(self.updates):
            self.update()
        return total

    def update(self) -> None:
        batch = random.sample(self.memory, min(self.batch_size, len(self.memory)))
        s = torch.tensor(np.array([b[0] for b in batch]))
        a = torch.tensor([b[1] for b in batch])
        r = torch.tensor(np.array([b[2] for b in batch]), dtype=torch.float32)
        s2 = torch.tensor(np.array([b[3] for b in batch]))
        done = torch.tensor([b[4] for b in batch], dtype=torch.float32)
        q_tot = sum(self.q[i](s[:, i]).gather(1, a[:, i:i + 1]).squeeze(1) for i in range(self.n))
        with torch.no_grad():
            q_next = sum(self.q_target[i](s2[:, i]).max(dim=1).values for i in range(self.n))
        target = r @ self.c + self.gamma * (1 - done) * q_next
        loss = ((q_tot - target) ** 2).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()

    def copy_target(self) -> None:
        self.q_target.load_state_dict(self.q.state_dict())
