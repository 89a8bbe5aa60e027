//! The OOD model file: a small, versioned, checksummed little-endian binary.
//!
//! ```text
//! offset           size              field
//! 0                8                 magic "RAILOOD\0"
//! 8                4   u32           format version (1)
//! 12               4   u32           N, beams
//! 16               4   f32           mu_m
//! 20               4   f32           delta_m
//! 24               4   f32           range_tolerance
//! 28               4 N f32           mean, beam 0 first
//! 28 + 4N          2 N (N + 1) f32   whitening W = L^-1, lower triangle row by row:
//!                                    W[0][0], W[1][0], W[1][1], W[2][0], ...
//! end - 4          4   u32           CRC-32 (IEEE) of every byte before it
//! ```
//!
//! The 72-beam model is 10,832 bytes. Floats are stored as their exact bit patterns,
//! so a saved model loads bit for bit. Loading checks, in order: magic, version, beam
//! count, length (naming the field a short file ends in), checksum, then rail-core's
//! own validation of the values. Saving is atomic (temp file, fsync, rename): an
//! existing file is replaced whole or not at all.

use crate::fsutil::write_atomic;
use rail_core::{ConfigError, OodModel};
use std::path::{Path, PathBuf};

/// File magic.
pub const MAGIC: [u8; 8] = *b"RAILOOD\0";
/// The format version this crate writes and reads.
pub const VERSION: u32 = 1;
const HEADER: usize = 28;

/// What is wrong with the bytes of a model file; offsets are byte offsets in the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelFormatError {
    /// The file ends inside a field.
    #[error("truncated: the file is {len} bytes long but field `{field}` spans bytes {offset}..{end}")]
    Truncated {
        /// The field the file ends in.
        field: &'static str,
        /// Where the field starts.
        offset: usize,
        /// Where it should end.
        end: usize,
        /// The file's length.
        len: usize,
    },
    /// Not a model file.
    #[error("bytes 0..8 are {found:?}, not the magic \"RAILOOD\\0\": not a RAIL OOD model file")]
    BadMagic {
        /// What was found.
        found: Vec<u8>,
    },
    /// Written by a newer (or unknown) version of the format.
    #[error("bytes 8..12: format version {found}, this build reads version {VERSION}")]
    UnsupportedVersion {
        /// The version in the file.
        found: u32,
    },
    /// A model for another LiDAR.
    #[error("bytes 12..16: the model is for {found} beams, expected {expected}")]
    BeamCount {
        /// Beams in the file.
        found: u32,
        /// Beams asked for.
        expected: usize,
    },
    /// Bytes after the checksum.
    #[error("{extra} unexpected bytes after the checksum at byte {offset}")]
    TrailingBytes {
        /// Where the checksum ends.
        offset: usize,
        /// How many bytes follow.
        extra: usize,
    },
    /// The checksum does not match: the file was corrupted.
    #[error("checksum mismatch at bytes {offset}..{}: stored {stored:#010x}, computed {computed:#010x} (corrupted file)", offset + 4)]
    Checksum {
        /// Where the checksum is.
        offset: usize,
        /// Stored value.
        stored: u32,
        /// Value computed from the bytes before it.
        computed: u32,
    },
    /// The values parse but rail-core rejects them.
    #[error("invalid model values: {0}")]
    Invalid(ConfigError),
}

/// Reading or writing a model file failed.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The bytes are not a valid model.
    #[error("{}: {error}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        error: ModelFormatError,
    },
}

/// Byte length of the file of an `n`-beam model.
pub const fn file_len(n: usize) -> usize {
    HEADER + 4 * n + 2 * n * (n + 1) + 4
}

/// Encode a model.
pub fn encode<const N: usize>(model: &OodModel<N>) -> Vec<u8> {
    let mut b = Vec::with_capacity(file_len(N));
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&(N as u32).to_le_bytes());
    for x in [model.mu_m(), model.delta_m(), model.range_tolerance()] {
        b.extend_from_slice(&x.to_le_bytes());
    }
    for x in model.mean() {
        b.extend_from_slice(&x.to_le_bytes());
    }
    for (i, row) in model.whitening().iter().enumerate() {
        for x in &row[..=i] {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

fn u32_at(b: &[u8], off: usize) -> u32 {
    u32::from_le_bytes([b[off], b[off + 1], b[off + 2], b[off + 3]])
}

fn f32_at(b: &[u8], off: usize) -> f32 {
    f32::from_bits(u32_at(b, off))
}

/// Decode a model for `N` beams.
pub fn decode<const N: usize>(b: &[u8]) -> Result<OodModel<N>, ModelFormatError> {
    use ModelFormatError::*;
    let len = b.len();
    let need = |field: &'static str, offset: usize, size: usize| {
        if len < offset + size {
            Err(Truncated { field, offset, end: offset + size, len })
        } else {
            Ok(())
        }
    };
    need("magic", 0, 8)?;
    if b[..8] != MAGIC {
        return Err(BadMagic { found: b[..8].to_vec() });
    }
    need("version", 8, 4)?;
    let version = u32_at(b, 8);
    if version != VERSION {
        return Err(UnsupportedVersion { found: version });
    }
    need("beams", 12, 4)?;
    let n = u32_at(b, 12);
    if n as usize != N {
        return Err(BeamCount { found: n, expected: N });
    }
    need("mu_m", 16, 4)?;
    need("delta_m", 20, 4)?;
    need("range_tolerance", 24, 4)?;
    let mean_off = HEADER;
    need("mean", mean_off, 4 * N)?;
    let w_off = mean_off + 4 * N;
    need("whitening", w_off, 2 * N * (N + 1))?;
    let crc_off = w_off + 2 * N * (N + 1);
    need("checksum", crc_off, 4)?;
    if len > crc_off + 4 {
        return Err(TrailingBytes { offset: crc_off + 4, extra: len - crc_off - 4 });
    }
    let stored = u32_at(b, crc_off);
    let computed = crc32fast::hash(&b[..crc_off]);
    if stored != computed {
        return Err(Checksum { offset: crc_off, stored, computed });
    }
    let mean: [f32; N] = core::array::from_fn(|i| f32_at(b, mean_off + 4 * i));
    let mut w = Box::new([[0.0f32; N]; N]);
    let mut off = w_off;
    for (i, row) in w.iter_mut().enumerate() {
        for x in &mut row[..=i] {
            *x = f32_at(b, off);
            off += 4;
        }
    }
    OodModel::new(mean, *w, f32_at(b, 16), f32_at(b, 20))
        .and_then(|m| m.with_range_tolerance(f32_at(b, 24)))
        .map_err(Invalid)
}

/// Save a model to `path`, atomically.
pub fn save<const N: usize>(path: impl AsRef<Path>, model: &OodModel<N>) -> Result<(), ModelFileError> {
    let path = path.as_ref();
    write_atomic(path, &encode(model)).map_err(|e| ModelFileError::Io { path: path.to_owned(), source: e.into_io() })
}

/// Load an `N`-beam model from `path`.
pub fn load<const N: usize>(path: impl AsRef<Path>) -> Result<OodModel<N>, ModelFileError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| ModelFileError::Io { path: path.to_owned(), source })?;
    decode(&bytes).map_err(|error| ModelFileError::Format { path: path.to_owned(), error })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> OodModel<3> {
        let w = [[2.0, 0.0, 0.0], [-0.5, 4.0, 0.0], [0.25, 0.125, 1.5]];
        OodModel::new([0.5, 0.25, 0.75], w, 1.7, 0.3).unwrap().with_range_tolerance(0.01).unwrap()
    }

    #[test]
    fn layout_is_as_documented() {
        let b = encode(&model());
        assert_eq!(b.len(), file_len(3));
        assert_eq!(file_len(72), 10_832);
        assert_eq!(&b[..8], b"RAILOOD\0");
        assert_eq!(u32_at(&b, 8), 1);
        assert_eq!(u32_at(&b, 12), 3);
        assert_eq!(f32_at(&b, 16), 1.7);
        assert_eq!(f32_at(&b, 28 + 4), 0.25); // mean[1]
        assert_eq!(f32_at(&b, 40 + 4), -0.5); // W[1][0]
        assert_eq!(f32_at(&b, 40 + 16), 0.125); // W[2][1]
        assert_eq!(decode::<3>(&b).unwrap(), model());
    }

    #[test]
    fn every_truncation_is_an_error_naming_a_field() {
        let b = encode(&model());
        for cut in 0..b.len() {
            match decode::<3>(&b[..cut]) {
                Err(ModelFormatError::Truncated { len, end, .. }) => {
                    assert_eq!(len, cut);
                    assert!(end > cut);
                }
                other => panic!("cut at {cut}: {other:?}"),
            }
        }
        let e = decode::<3>(&b[..30]).unwrap_err();
        assert_eq!(e.to_string(), "truncated: the file is 30 bytes long but field `mean` spans bytes 28..40");
    }

    #[test]
    fn every_single_byte_corruption_is_caught() {
        let b = encode(&model());
        for i in 0..b.len() {
            let mut c = b.clone();
            c[i] ^= 0x10;
            assert!(decode::<3>(&c).is_err(), "flip at byte {i} went unnoticed");
        }
        let mut c = b.clone();
        c[50] ^= 1;
        assert!(matches!(decode::<3>(&c), Err(ModelFormatError::Checksum { offset: 64, .. })));
        let mut c = b.clone();
        c[8] = 2;
        assert_eq!(decode::<3>(&c), Err(ModelFormatError::UnsupportedVersion { found: 2 }));
        assert!(matches!(decode::<4>(&b), Err(ModelFormatError::BeamCount { found: 3, expected: 4 })));
        let mut c = b.clone();
        c.push(0);
        assert!(matches!(decode::<3>(&c), Err(ModelFormatError::TrailingBytes { extra: 1, .. })));
    }

    #[test]
    fn save_is_atomic_and_load_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ood.bin");
        save(&p, &model()).unwrap();
        assert_eq!(load::<3>(&p).unwrap(), model());
        // Saving into a missing directory fails and leaves nothing behind.
        let bad = dir.path().join("missing/ood.bin");
        assert!(matches!(save(&bad, &model()), Err(ModelFileError::Io { .. })));
        // Replacing an existing model leaves no temporary file behind.
        save(&p, &model()).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "temporary files left: {names:?}");
        std::fs::write(&p, &encode(&model())[..50]).unwrap();
        let e = load::<3>(&p).unwrap_err().to_string();
        assert!(e.contains("ood.bin") && e.contains("truncated") && e.contains("whitening"), "{e}");
    }
}
