//! A hash map for integer grid keys (voxel, block and edge coordinates): a multiply-rotate
//! hasher with a MurmurHash3 finaliser. The default SipHash is several times slower and its DoS
//! resistance buys nothing for keys we compute ourselves; the fixed seed keeps runs repeatable.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// The hasher behind [`GridMap`].
#[derive(Default)]
pub struct GridHasher(u64);

impl Hasher for GridHasher {
    fn finish(&self) -> u64 {
        // Every input bit reaches the low bits hashbrown uses.
        let mut z = self.0;
        z = (z ^ (z >> 33)).wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        z = (z ^ (z >> 33)).wrapping_mul(0xC4CE_B9FE_1A85_EC53);
        z ^ (z >> 33)
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(23) ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_u32(&mut self, v: u32) {
        self.write_u64(u64::from(v));
    }
    fn write_i32(&mut self, v: i32) {
        self.write_u64(u64::from(v as u32));
    }
    fn write_u8(&mut self, v: u8) {
        self.write_u64(u64::from(v));
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

/// A `HashMap` keyed by grid coordinates, hashed with [`GridHasher`].
pub type GridMap<K, V> = HashMap<K, V, BuildHasherDefault<GridHasher>>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;
    use std::hash::BuildHasher;

    #[test]
    fn neighbouring_keys_spread_over_the_low_bits() {
        // hashbrown picks buckets from the low bits: a 16^3 block of keys must not collide
        // there much more than random hashes would (4096 keys into 2^12 buckets: ~2590 used).
        let build = BuildHasherDefault::<GridHasher>::default();
        let buckets: HashSet<u64> = (0..16i32)
            .flat_map(|a| (0..16i32).flat_map(move |b| (0..16i32).map(move |c| [a, b, c])))
            .map(|k| build.hash_one(k) & 0xFFF)
            .collect();
        assert!(buckets.len() > 2400, "{} of 4096 buckets", buckets.len());
        let mut m: GridMap<([i32; 3], u8), u32> = GridMap::default();
        m.insert(([1, -2, 3], 0), 7);
        assert_eq!(m.get(&([1, -2, 3], 0)), Some(&7));
        assert_eq!(m.get(&([1, -2, 3], 1)), None);
    }
}
