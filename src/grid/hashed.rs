//! Hashed cell storage for sparse scenes (the lecture's last idea; Lagae and Dutre 2008): only
//! non-empty cells are stored, in an open-addressing hash table keyed by the cell's linear
//! index. The DDA still walks the dense index space and looks each cell up; an empty cell costs
//! one probe that finds an empty slot.

/// One table entry; `key == EMPTY_KEY` marks a free slot. `#[repr(C)]` so it can be uploaded.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct HashSlot {
    /// Linear cell index, or `EMPTY_KEY`.
    pub key: u32,
    /// First entry of the cell in `prim_ids`.
    pub start: u32,
    /// Number of triangles in the cell.
    pub count: u32,
}

/// Key of a free slot (no cell has this index: grids are capped below it).
pub const EMPTY_KEY: u32 = u32::MAX;

/// murmur3's 32-bit finaliser: neighbouring cell indices land far apart.
#[inline]
pub fn hash_cell(mut k: u32) -> u32 {
    k ^= k >> 16;
    k = k.wrapping_mul(0x85eb_ca6b);
    k ^= k >> 13;
    k = k.wrapping_mul(0xc2b2_ae35);
    k ^ (k >> 16)
}

/// The hash table of non-empty cells, linear probing, load factor at most 1/2.
#[derive(Clone, Debug)]
pub struct HashedCells {
    /// Power-of-two number of slots.
    pub slots: Vec<HashSlot>,
    /// Longest probe sequence any stored key needs (bounds every lookup, also of absent keys).
    pub max_probe: u32,
}

impl HashedCells {
    /// Builds the table from `(cell index, start, count)` of every non-empty cell.
    pub fn new(cells: impl ExactSizeIterator<Item = (u32, u32, u32)>) -> HashedCells {
        let size = (cells.len() * 2).max(2).next_power_of_two();
        let mask = size as u32 - 1;
        let mut slots = vec![HashSlot { key: EMPTY_KEY, start: 0, count: 0 }; size];
        let mut max_probe = 1;
        for (key, start, count) in cells {
            let mut i = hash_cell(key) & mask;
            let mut probe = 1;
            while slots[i as usize].key != EMPTY_KEY {
                i = (i + 1) & mask;
                probe += 1;
            }
            slots[i as usize] = HashSlot { key, start, count };
            max_probe = max_probe.max(probe);
        }
        HashedCells { slots, max_probe }
    }

    /// `(start, count)` of cell `key`; `(0, 0)` when the cell is empty.
    #[inline]
    pub fn lookup(&self, key: u32) -> (u32, u32) {
        let mask = self.slots.len() as u32 - 1;
        let mut i = hash_cell(key) & mask;
        for _ in 0..self.max_probe {
            let slot = self.slots[i as usize];
            if slot.key == key {
                return (slot.start, slot.count);
            }
            if slot.key == EMPTY_KEY {
                break;
            }
            i = (i + 1) & mask;
        }
        (0, 0)
    }

    /// Bytes of the table.
    pub fn memory_bytes(&self) -> u64 {
        (self.slots.len() * std::mem::size_of::<HashSlot>()) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_stored_cell_and_no_other() {
        let cells: Vec<(u32, u32, u32)> = (0..1000u32).map(|i| (i * 7919 % 100_003, i * 3, i % 5 + 1)).collect();
        let table = HashedCells::new(cells.iter().copied());
        assert_eq!(table.slots.len(), 2048);
        for &(k, s, c) in &cells {
            assert_eq!(table.lookup(k), (s, c));
        }
        let stored: std::collections::HashSet<u32> = cells.iter().map(|c| c.0).collect();
        for k in 0..100_003 {
            if !stored.contains(&k) {
                assert_eq!(table.lookup(k), (0, 0), "key {k}");
            }
        }
    }
}
