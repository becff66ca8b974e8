"""Rate limiting like Reverb's `SampleToInsertRatio`: learner and actors wait for each other, not the clock.

With `spi` samples per insert, `diff = spi * inserted - sampled` stays within `offset ± error`, where
`offset = spi * min_size`: the learner samples only after `min_size` inserts and while sampling keeps
`diff >= offset - error`; actors insert while it keeps `diff <= offset + error`. So how many updates the
learner makes per env step does not depend on how fast either side runs.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class SampleToInsertRatio:
    samples_per_insert: float
    min_size: int
    error: float  # slack in sampled transitions either side of the target ratio

    @classmethod
    def from_tolerance(
        cls, samples_per_insert: float, min_size: int, tolerance: float, batch_size: int, chunk_size: int = 1
    ) -> SampleToInsertRatio:
        """Acme's convention: error = tolerance * min_size * spi, but never less than two learner batches, nor
        than half of one actor chunk's worth of samples plus a batch: inserts come in whole chunks, and a band
        narrower than that can leave the learner unable to sample and the actors unable to insert at once."""
        error = max(tolerance * min_size * samples_per_insert, 2.0 * batch_size)
        return cls(samples_per_insert, min_size, max(error, (samples_per_insert * chunk_size + batch_size) / 2 + 1))

    def _diff(self, inserted: int, sampled: int) -> float:
        return self.samples_per_insert * inserted - sampled

    def can_sample(self, inserted: int, sampled: int, count: int) -> bool:
        if inserted < self.min_size:
            return False
        offset = self.samples_per_insert * self.min_size
        return self._diff(inserted, sampled + count) >= offset - self.error

    def can_insert(self, inserted: int, sampled: int, count: int) -> bool:
        if inserted < self.min_size:
            return True
        offset = self.samples_per_insert * self.min_size
        return self._diff(inserted + count, sampled) <= offset + self.error
