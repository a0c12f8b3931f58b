import numpy as np
import torch

from hw4lib.buffer import ReplayBuffer


def fill(buffer, n, start=0):
    for i in range(start, start + n):
        buffer.add(np.full(3, i, np.float64), np.full(2, -i / 100), float(i), np.full(3, i + 1), i % 2 == 0)


def test_shapes_and_dtypes():
    b = ReplayBuffer(3, 2, capacity=10)
    fill(b, 4)
    batch = b.sample(6)
    assert batch.obs.shape == (6, 3) and batch.next_obs.shape == (6, 3)
    assert batch.action.shape == (6, 2)
    assert batch.reward.shape == (6,) and batch.terminated.shape == (6,)
    for t in batch:
        assert t.dtype == torch.float32


def test_samples_only_filled_slots_and_rows_stay_aligned():
    b = ReplayBuffer(3, 2, capacity=100)
    fill(b, 7)
    batch = b.sample(2000)
    assert set(batch.reward.tolist()) == set(float(i) for i in range(7))  # never an empty slot (reward 0 is slot 0)
    assert torch.equal(batch.obs[:, 0], batch.reward)          # s_j belongs to r_j
    assert torch.equal(batch.next_obs[:, 0], batch.reward + 1)  # and s'_j too
    assert torch.equal(batch.terminated, (batch.reward % 2 == 0).float())


def test_wrap_around_overwrites_oldest():
    b = ReplayBuffer(3, 2, capacity=5)
    fill(b, 8)  # items 0..7; 0, 1, 2 overwritten by 5, 6, 7
    assert len(b) == 5 and b.pos == 3
    assert sorted(b.reward.tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert set(b.sample(500).reward.tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}


def test_state_dict_round_trip_continues_identically():
    a = ReplayBuffer(3, 2, capacity=6, seed=3)
    fill(a, 9)
    a.sample(4)
    b = ReplayBuffer(3, 2, capacity=6, seed=99)
    b.load_state_dict(a.state_dict())
    for _ in range(3):
        x, y = a.sample(5), b.sample(5)
        assert all(torch.equal(u, v) for u, v in zip(x, y))
    fill(a, 2, start=20)
    fill(b, 2, start=20)
    assert torch.equal(a.reward, b.reward) and a.pos == b.pos


def test_empty_buffer_refuses_to_sample():
    import pytest

    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2, capacity=5).sample(1)
