//! The checksum of every dataset's data (HDF5 checksums only the metadata).

use hdf5::H5Type;

/// The attribute of every dataset that holds its checksum ([`rows_checksum`] of all its
/// rows). HDF5 checksums the metadata of the files granmpi writes (superblock, object
/// headers), not the data; this covers the data.
pub const CHECKSUM: &str = "checksum";

/// The element types of granmpi's datasets, hashed by their little-endian bytes.
pub trait Checksummed: H5Type + Copy {
    /// Appends the value's little-endian bytes.
    fn push_le(self, out: &mut Vec<u8>);
}

macro_rules! checksummed {
    ($($t:ty),*) => {$(
        impl Checksummed for $t {
            fn push_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
checksummed!(u8, u32, u64, f64);

/// The checksum of rows `first`, `first + 1`, ... of a dataset, `data` holding them
/// flattened (`width` values per row): the wrapping sum over the rows of the XXH3 hash of
/// the row's little-endian bytes, seeded by the row's index. A sum, so that every rank adds
/// the hashes of its own rows and the ranks' sums add up to the whole dataset's; the index
/// in the seed tells a moved or swapped row.
pub fn rows_checksum<T: Checksummed>(data: &[T], width: usize, first: usize) -> u64 {
    let w = width.max(1);
    let mut buf = Vec::with_capacity(w * std::mem::size_of::<T>());
    let mut sum = 0u64;
    for (r, row) in data.chunks(w).enumerate() {
        buf.clear();
        for &v in row {
            v.push_le(&mut buf);
        }
        let h = xxhash_rust::xxh3::xxh3_64_with_seed(&buf, (first + r) as u64);
        sum = sum.wrapping_add(h);
    }
    sum
}
