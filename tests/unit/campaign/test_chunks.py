"""How the cases still to fly are cut into Dask tasks (engine.chunks): every case once, one
mission a chunk, large chunks while much is left and small ones at the end."""
from __future__ import annotations

import pytest

from ruvifist_hil.campaign import engine
from ruvifist_hil.campaign.spec import loads_campaign


def _campaign(samples: int, missions: str = "[s_path]"):
    return loads_campaign(f"missions: {missions}\nsamples: {samples}\nseed: 1\n"
                          "factors: {mass: {normal: [1.0, 0.05]}}\n")


@pytest.mark.parametrize("samples, workers", [(10_000, 2), (300, 2), (7, 4), (1, 1), (5_000, 16)])
def test_every_case_is_in_exactly_one_chunk_and_the_chunks_shrink_towards_the_end(samples, workers):
    c = _campaign(samples)
    out = engine.chunks(c, list(range(samples)), workers)
    assert sorted(i for ch in out for i in ch) == list(range(samples))
    sizes = [len(ch) for ch in out]
    assert max(sizes) <= engine.CHUNK_MAX
    assert sizes == sorted(sizes, reverse=True)  # the last tasks are the small ones
    # the workers finish together: the last chunk of each worker is a small part of the work
    assert sum(sizes[-workers:]) <= max(engine.CHUNK_MIN * workers, samples // 8)


def test_a_large_campaign_is_few_tasks_and_resume_cuts_only_what_is_left():
    c = _campaign(10_000)
    assert len(engine.chunks(c, list(range(10_000)), 2)) <= 60  # (157 with 64-case chunks)
    left = [i for i in range(10_000) if i % 3 == 0]  # what a resumed sweep still has to fly
    out = engine.chunks(c, left, 2)
    assert sorted(i for ch in out for i in ch) == left


def test_no_chunk_mixes_missions():
    c = _campaign(50, "[s_path, l_shape]")  # cases 0-49 the S-path, 50-99 the L-shape
    out = engine.chunks(c, list(range(100)), 2)
    assert all(len({i // 50 for i in ch}) == 1 for ch in out)
    assert sorted(i for ch in out for i in ch) == list(range(100))
