//! The chunk compression of a log: its own file, so that the recorder and the MCAP writer both use it
//! and neither imports the other in a circle.

/// How each chunk of the log is compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    None,
    Lz4,
    Zstd,
}

impl Codec {
    pub const ALL: [Codec; 3] = [Codec::None, Codec::Lz4, Codec::Zstd];

    /// The mcap crate's setting for it (None: uncompressed chunks), for the benchmark's raw writer.
    pub fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Codec::None => None,
            Codec::Lz4 => Some(mcap::Compression::Lz4),
            Codec::Zstd => Some(mcap::Compression::Zstd),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Codec::None => "none",
            Codec::Lz4 => "lz4",
            Codec::Zstd => "zstd",
        }
    }
}
