"""An int64-key -> slot hash table in numpy: open addressing with linear probing, vectorised.

The static map needs, per sweep, to look up some 25k voxel keys among millions and to add the
new ones, in time proportional to the sweep (not to the map). A sorted key array merged with
``np.searchsorted`` looks up fast but pays an O(map) ``np.insert`` per sweep; a Python dict
costs some 100 bytes and 70 ns of interpreter time per key. This table does both in numpy:

- a power-of-two table of entries, each a key (EMPTY = -1, TOMB = -2 for deleted entries, so
  probe chains stay intact) and the slot that key owns in the caller's dense value arrays, side
  by side in one 16-byte row: a lookup's random reads into a table of megabytes then miss the
  cache once per probe, not once for the key and again for its slot;
- a batch probes all its keys at once, one step of the chain per iteration, keeping only the
  unresolved ones (at load <= 1/2 linear probing needs about 1.5-2.5 probes on average);
- a batch of new keys claims empty entries "write, then read back": where several claim the
  same entry in one step, the one whose key was stored wins and the others probe on;
- the table doubles (re-inserting live keys) when live + deleted entries pass half of it.

Keys must be non-negative (rugslam.geometry.voxel_keys packs 63 bits). Slots are allocated
densely with a free list, so value arrays stay as large as the live voxels, not the history.
"""

from __future__ import annotations

import numpy as np

EMPTY = -1
TOMB = -2
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing: spreads packed coordinates


class VoxelHash:
    """Maps non-negative int64 keys to dense slots 0..capacity-1 (reused after deletion)."""

    def __init__(self, capacity: int = 1 << 12) -> None:
        bits = max(4, int(np.ceil(np.log2(max(capacity, 16)))))
        self._alloc(bits)
        self._next_slot = 0
        self._free = np.zeros(0, np.int64)  # slots released by deletion, reused first
        self.live = 0  # keys present

    def _alloc(self, bits: int) -> None:
        self._bits = bits
        self._mask = (1 << bits) - 1
        self._table = np.full((1 << bits, 2), EMPTY, np.int64)  # per entry: key, slot (-1: none)
        self._used = 0  # entries live or deleted (both lengthen probe chains)

    @property
    def _keys(self) -> np.ndarray:
        """The key of each entry (a view: EMPTY, TOMB or a key)."""
        return self._table[:, 0]

    @property
    def _slots(self) -> np.ndarray:
        """The slot of each entry (a view: -1 where none)."""
        return self._table[:, 1]

    def __len__(self) -> int:
        return self.live

    @property
    def slot_capacity(self) -> int:
        """Slots handed out so far (live ones and free ones): the size value arrays need."""
        return self._next_slot

    def _hash(self, keys: np.ndarray) -> np.ndarray:
        h = keys.astype(np.uint64) * _GOLDEN  # wraps modulo 2^64 by design
        return (h >> np.uint64(64 - self._bits)).astype(np.int64)

    def _find(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Table position and slot of each key, -1 (both) where absent."""
        keys = np.asarray(keys, np.int64)
        at, slots = np.full(len(keys), -1, np.int64), np.full(len(keys), -1, np.int64)
        pos = self._hash(keys)
        # the first probe of every key, whole arrays (most keys end there)
        entries = np.take(self._table, pos, axis=0)  # key and slot: one read per probe
        hit = entries[:, 0] == keys
        np.copyto(at, pos, where=hit)
        np.copyto(slots, entries[:, 1], where=hit)
        todo = np.flatnonzero(~hit & (entries[:, 0] != EMPTY))  # TOMB or another key: probe on
        pos = (pos[todo] + 1) & self._mask
        while todo.size:
            entries = np.take(self._table, pos, axis=0)
            hit = entries[:, 0] == keys[todo]
            at[todo[hit]], slots[todo[hit]] = pos[hit], entries[hit, 1]
            go_on = ~hit & (entries[:, 0] != EMPTY)
            todo, pos = todo[go_on], (pos[go_on] + 1) & self._mask
        return at, slots

    def _positions(self, keys: np.ndarray) -> np.ndarray:
        """Table position of each key, -1 where absent."""
        return self._find(keys)[0]

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """Slot of each key (-1 where absent)."""
        return self._find(keys)[1]

    def insert(self, keys: np.ndarray) -> np.ndarray:
        """Add keys that are absent and distinct (the caller checked with lookup); their new slots."""
        keys = np.asarray(keys, np.int64)
        n = len(keys)
        if n == 0:
            return np.zeros(0, np.int64)
        if 2 * (self._used + n) > len(self._keys):
            self._grow(self.live + n)
        reuse = self._free[:n]
        self._free = self._free[n:]
        fresh = np.arange(self._next_slot, self._next_slot + n - len(reuse), dtype=np.int64)
        self._next_slot += len(fresh)
        slots = np.concatenate([reuse, fresh])
        self._place(keys, slots)
        self.live += n
        return slots

    def _place(self, keys: np.ndarray, slots: np.ndarray) -> None:
        pos = self._hash(keys)
        todo = np.arange(len(keys))
        table_keys, table_slots = self._keys, self._slots
        while todo.size:
            open_ = table_keys[pos] < 0  # EMPTY or TOMB: the key is absent, so either may take it
            cand, cpos = todo[open_], pos[open_]
            was = table_keys[cpos]
            table_keys[cpos] = keys[cand]  # several may write one entry: the last one stays
            won = table_keys[cpos] == keys[cand]
            table_slots[cpos[won]] = slots[cand[won]]
            self._used += int(np.count_nonzero(was[won] == EMPTY))
            placed = np.zeros(len(todo), bool)
            placed[np.flatnonzero(open_)[won]] = True
            todo, pos = todo[~placed], (pos[~placed] + 1) & self._mask

    def delete(self, keys: np.ndarray) -> np.ndarray:
        """Remove keys (absent ones are ignored); the slots they held, now free for reuse."""
        pos = self._positions(np.unique(np.asarray(keys, np.int64)))
        pos = pos[pos >= 0]
        freed = self._slots[pos].copy()
        self._table[pos] = (TOMB, -1)
        self._free = np.concatenate([self._free, freed])
        self.live -= len(pos)
        return freed

    def items(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys, slots) of every live entry, in table order."""
        live = self._keys >= 0
        return self._keys[live], self._slots[live]

    def _grow(self, need: int) -> None:
        keys, slots = self.items()
        bits = self._bits
        while (1 << bits) < 4 * max(need, 1):  # rebuilt at load <= 1/4: room to fill to 1/2
            bits += 1
        self._alloc(bits)
        self._place(keys, slots)
