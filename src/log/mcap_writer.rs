//! A chunked MCAP writer whose memory stays put over a long run.
//!
//! The `mcap` crate's writer (which armrt wrote with until 2026-12-23 and still reads with) allocates each chunk's
//! message indexes afresh, growing them by doubling through the 16–128 KiB sizes, and frees them when the
//! chunk closes; the chunk index it keeps for the summary is a heap entry and a map per chunk. Over an hour
//! those left the supervisor's glibc heap growing by about 11 kB/min where its live bytes grew by 3.4 (issue
//! 26, docs/benchmarks.md). This writer keeps every buffer from chunk to chunk (the chunk's records, the
//! compressed copy, one message index per channel), so after the first chunk nothing is allocated or freed;
//! the chunk index is a fixed-size entry per chunk in one vector reserved up front, above glibc's mmap
//! threshold, so it is resident only as far as it is filled and never leaves holes in the heap. It is also
//! the faster writer: a message is one copy into the chunk buffer and one index entry (no map lookups, no
//! streaming compressor call, no CRC per record); the chunk is compressed and checksummed once, whole. (A
//! version that handed the records to zstd's streaming context 64 KiB at a time, to spread the compression
//! over the chunk, cost twice the supervisor's recording CPU at 10 kHz and did not change the plant's misses:
//! docs/benchmarks.md, 2026-12-24.)
//!
//! The file is plain MCAP (<https://mcap.dev/spec>): schemas and channels inside the chunks before the
//! messages that need them, message indexes after each chunk, metadata records between chunks, and a summary
//! with schemas, channels, statistics, chunk and metadata indexes and summary offsets, data-section and
//! summary CRCs. tests/log_readers.rs reads it with the `mcap` crate, the Python `mcap` and `mcap-ros2`
//! readers and rosbags.

use super::codec::Codec;
use std::collections::BTreeMap;
use std::io::{self, Write};

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Channel ids are 1..=MAX_CHANNELS, so that a chunk index entry is a fixed-size value.
pub const MAX_CHANNELS: usize = 16;

/// Chunk index entries reserved when a file begins: 4 096 × 112 B, above glibc's mmap threshold (so the
/// vector is its own mapping, resident page by page as it fills: 5.7 h of 5 s chunks before it first grows).
const CHUNK_INDEX_RESERVE: usize = 4096;

/// Message index entries reserved per channel: 8 192 × 16 B, 128 KiB, mapped too (a 5 s chunk at 1 kHz holds
/// 5 000 per channel, a 4 MiB chunk at 10 kHz about 5 500), so that even a split run's every new file grows
/// none of them through the heap.
const MESSAGE_INDEX_RESERVE: usize = 8192;

/// One chunk's entry of the summary's chunk index. The message index records follow the chunk in channel
/// order, so their offsets are kept as lengths.
#[derive(Clone, Copy)]
struct ChunkEntry {
    message_start_time: u64,
    message_end_time: u64,
    chunk_start_offset: u64,
    chunk_length: u64,
    compressed_size: u64,
    uncompressed_size: u64,
    /// Length of channel id `i + 1`'s message index record, 0 where the chunk has no message of it.
    message_index_lengths: [u32; MAX_CHANNELS],
}

struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct ChannelInfo {
    schema_id: u16,
    topic: String,
    message_encoding: String,
}

struct MetadataEntry {
    offset: u64,
    length: u64,
    name: String,
}

/// The sink, counting the bytes written and checksumming the data section as it goes.
struct Counted<W: Write> {
    inner: W,
    position: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Counted<W> {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.crc.update(bytes);
        self.position += bytes.len() as u64;
        Ok(())
    }
}

/// Little-endian record encoding into a byte vector.
trait Put {
    fn u8(&mut self, v: u8);
    fn u16(&mut self, v: u16);
    fn u32(&mut self, v: u32);
    fn u64(&mut self, v: u64);
    fn str(&mut self, s: &str);
    /// Opcode and a length to be patched by [`Put::end_record`]; returns where the record starts.
    fn begin_record(&mut self, opcode: u8) -> usize;
    fn end_record(&mut self, start: usize);
}

impl Put for Vec<u8> {
    fn u8(&mut self, v: u8) {
        self.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn begin_record(&mut self, opcode: u8) -> usize {
        let start = self.len();
        self.u8(opcode);
        self.u64(0);
        start
    }
    fn end_record(&mut self, start: usize) {
        let length = (self.len() - start - 9) as u64;
        self[start + 1..start + 9].copy_from_slice(&length.to_le_bytes());
    }
}

fn string_map(buf: &mut Vec<u8>, map: &BTreeMap<String, String>) {
    let at = buf.len();
    buf.u32(0);
    for (key, value) in map {
        buf.str(key);
        buf.str(value);
    }
    let length = (buf.len() - at - 4) as u32;
    buf[at..at + 4].copy_from_slice(&length.to_le_bytes());
}

fn invalid(what: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, what)
}

pub struct McapWriter<W: Write> {
    out: Counted<W>,
    codec: Codec,
    /// A chunk is closed once its records add up to this many bytes.
    chunk_bytes: usize,
    /// The open chunk's records, uncompressed; kept from chunk to chunk.
    chunk: Vec<u8>,
    /// Log times of the open chunk's first and last message.
    chunk_bounds: Option<(u64, u64)>,
    /// (log time, offset in the chunk) of each message of the open chunk, by channel id − 1.
    message_index: [Vec<(u64, u64)>; MAX_CHANNELS],
    /// The compressed chunk; kept from chunk to chunk.
    compressed: Vec<u8>,
    /// A message index record being encoded; kept.
    record: Vec<u8>,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    schemas: Vec<Schema>,
    channels: Vec<ChannelInfo>,
    chunk_index: Vec<ChunkEntry>,
    metadata_index: Vec<MetadataEntry>,
    message_counts: [u64; MAX_CHANNELS],
    bounds: Option<(u64, u64)>,
    finished: bool,
}

impl<W: Write> McapWriter<W> {
    /// Writes the magic and the header; chunks close at `chunk_bytes` of records.
    pub fn new(
        out: W,
        profile: &str,
        library: &str,
        codec: Codec,
        chunk_bytes: u64,
    ) -> io::Result<Self> {
        let chunk_bytes = usize::try_from(chunk_bytes)
            .map_err(|_| invalid(format!("chunk size {chunk_bytes} B is too large")))?;
        let zstd = match codec {
            Codec::Zstd => Some(zstd::bulk::Compressor::new(0)?),
            Codec::None | Codec::Lz4 => None,
        };
        let mut writer = Self {
            out: Counted {
                inner: out,
                position: 0,
                crc: crc32fast::Hasher::new(),
            },
            codec,
            chunk_bytes,
            // A message may take the chunk past its size before it is closed.
            chunk: Vec::with_capacity(chunk_bytes.saturating_add(64 << 10)),
            chunk_bounds: None,
            message_index: std::array::from_fn(|_| Vec::new()),
            compressed: Vec::new(),
            record: Vec::new(),
            zstd,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_index: Vec::with_capacity(CHUNK_INDEX_RESERVE),
            metadata_index: Vec::new(),
            message_counts: [0; MAX_CHANNELS],
            bounds: None,
            finished: false,
        };
        writer.out.write_all(MAGIC)?;
        let mut header = Vec::new();
        let start = header.begin_record(op::HEADER);
        header.str(profile);
        header.str(library);
        header.end_record(start);
        writer.out.write_all(&header)?;
        Ok(writer)
    }

    /// A schema; returns its id. It is written into the open chunk, ahead of any message that needs it.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = u16::try_from(self.schemas.len() + 1)
            .map_err(|_| invalid("too many schemas".into()))?;
        let start = self.chunk.begin_record(op::SCHEMA);
        self.chunk.u16(id);
        self.chunk.str(name);
        self.chunk.str(encoding);
        self.chunk.u32(data.len() as u32);
        self.chunk.extend_from_slice(data);
        self.chunk.end_record(start);
        self.schemas.push(Schema {
            name: name.into(),
            encoding: encoding.into(),
            data: data.into(),
        });
        Ok(id)
    }

    /// A channel without metadata; returns its id (1..=[`MAX_CHANNELS`]).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
    ) -> io::Result<u16> {
        if self.channels.len() == MAX_CHANNELS {
            return Err(invalid(format!(
                "more than {MAX_CHANNELS} channels (adding {topic})"
            )));
        }
        let id = self.channels.len() as u16 + 1;
        self.message_index[self.channels.len()].reserve(MESSAGE_INDEX_RESERVE);
        let start = self.chunk.begin_record(op::CHANNEL);
        self.chunk.u16(id);
        self.chunk.u16(schema_id);
        self.chunk.str(topic);
        self.chunk.str(message_encoding);
        self.chunk.u32(0);
        self.chunk.end_record(start);
        self.channels.push(ChannelInfo {
            schema_id,
            topic: topic.into(),
            message_encoding: message_encoding.into(),
        });
        Ok(id)
    }

    /// One message: a copy into the open chunk and an entry of its message index. Allocates nothing once the
    /// buffers have grown to a chunk's worth.
    pub fn write_message(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> io::Result<()> {
        let index = usize::from(channel_id).wrapping_sub(1);
        if index >= self.channels.len() {
            return Err(invalid(format!("message on unknown channel {channel_id}")));
        }
        let offset = self.chunk.len() as u64;
        self.chunk.u8(op::MESSAGE);
        self.chunk.u64(2 + 4 + 8 + 8 + data.len() as u64);
        self.chunk.u16(channel_id);
        self.chunk.u32(sequence);
        self.chunk.u64(log_time);
        self.chunk.u64(publish_time);
        self.chunk.extend_from_slice(data);
        self.message_index[index].push((log_time, offset));
        self.message_counts[index] += 1;
        self.chunk_bounds = Some(match self.chunk_bounds {
            None => (log_time, log_time),
            Some((first, last)) => (first.min(log_time), last.max(log_time)),
        });
        if self.chunk.len() >= self.chunk_bytes {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// A metadata record, between chunks (the open one is closed first).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> io::Result<()> {
        self.close_chunk()?;
        let mut record = Vec::new();
        let start = record.begin_record(op::METADATA);
        record.str(name);
        string_map(&mut record, metadata);
        record.end_record(start);
        let offset = self.out.position;
        self.out.write_all(&record)?;
        self.metadata_index.push(MetadataEntry {
            offset,
            length: record.len() as u64,
            name: name.into(),
        });
        Ok(())
    }

    /// Closes the open chunk and pushes everything written to the sink: a reader of the file up to here has
    /// every message so far.
    pub fn flush(&mut self) -> io::Result<()> {
        self.close_chunk()?;
        self.out.inner.flush()
    }

    /// The open chunk compressed into `self.compressed` (true), or left as it is (false: no compression).
    fn compress_chunk(&mut self) -> io::Result<bool> {
        match self.codec {
            Codec::None => Ok(false),
            Codec::Zstd => {
                // The bound of a full buffer, not of this chunk: chunks differ by a message's bytes, and a
                // bound that grew with each would reallocate.
                let bound = zstd::zstd_safe::compress_bound(self.chunk.capacity());
                self.compressed.clear();
                self.compressed.reserve(bound);
                let zstd = self
                    .zstd
                    .as_mut()
                    .ok_or_else(|| invalid("zstd compressor missing".into()))?;
                zstd.compress_to_buffer(&self.chunk, &mut self.compressed)?;
                Ok(true)
            }
            Codec::Lz4 => {
                // An LZ4 frame, as the mcap crate writes it (no block checksums; MCAP has the chunk's CRC).
                // The lz4 crate allocates its context per frame: lz4 is never a default here.
                self.compressed.clear();
                let mut encoder = lz4::EncoderBuilder::new()
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .build(&mut self.compressed)?;
                encoder.write_all(&self.chunk)?;
                let (_, result) = encoder.finish();
                result?;
                Ok(true)
            }
        }
    }

    /// The open chunk's message indexes after it, their lengths into its chunk index entry; emptied.
    fn write_message_indexes(&mut self, entry: &mut ChunkEntry) -> io::Result<()> {
        for (i, index) in self.message_index.iter_mut().enumerate() {
            if index.is_empty() {
                continue;
            }
            self.record.clear();
            let start = self.record.begin_record(op::MESSAGE_INDEX);
            self.record.u16(i as u16 + 1);
            self.record.u32((index.len() * 16) as u32);
            for &(log_time, offset) in index.iter() {
                self.record.u64(log_time);
                self.record.u64(offset);
            }
            self.record.end_record(start);
            self.out.write_all(&self.record)?;
            entry.message_index_lengths[i] = self.record.len() as u32;
            index.clear();
        }
        Ok(())
    }

    /// The open chunk, compressed whole, then its message indexes; nothing if it is empty.
    fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let uncompressed_crc = crc32fast::hash(&self.chunk);
        let records: &[u8] = if self.compress_chunk()? {
            &self.compressed
        } else {
            &self.chunk
        };
        let (message_start_time, message_end_time) = self.chunk_bounds.unwrap_or((0, 0));
        let compression = self.codec_name();
        let chunk_start_offset = self.out.position;
        let content = 8 + 8 + 8 + 4 + 4 + compression.len() as u64 + 8 + records.len() as u64;
        let mut head = [0u8; 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            head[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&[op::CHUNK]);
        put(&content.to_le_bytes());
        put(&message_start_time.to_le_bytes());
        put(&message_end_time.to_le_bytes());
        put(&(self.chunk.len() as u64).to_le_bytes());
        put(&uncompressed_crc.to_le_bytes());
        put(&(compression.len() as u32).to_le_bytes());
        put(compression.as_bytes());
        put(&(records.len() as u64).to_le_bytes());
        self.out.write_all(&head[..at])?;
        self.out.write_all(records)?;
        let entry_sizes = (records.len() as u64, self.chunk.len() as u64);
        let mut entry = ChunkEntry {
            message_start_time,
            message_end_time,
            chunk_start_offset,
            chunk_length: self.out.position - chunk_start_offset,
            compressed_size: entry_sizes.0,
            uncompressed_size: entry_sizes.1,
            message_index_lengths: [0; MAX_CHANNELS],
        };
        self.write_message_indexes(&mut entry)?;
        self.chunk_index.push(entry);
        if let Some((start, end)) = self.chunk_bounds {
            self.bounds = Some(match self.bounds {
                None => (start, end),
                Some((first, last)) => (first.min(start), last.max(end)),
            });
        }
        self.chunk.clear();
        self.chunk_bounds = None;
        Ok(())
    }

    fn codec_name(&self) -> &'static str {
        match self.codec {
            Codec::None => "",
            Codec::Lz4 => "lz4",
            Codec::Zstd => "zstd",
        }
    }

    /// The summary's schema records.
    fn summarize_schemas(&self, summary: &mut Vec<u8>) {
        for (i, schema) in self.schemas.iter().enumerate() {
            let start = summary.begin_record(op::SCHEMA);
            summary.u16(i as u16 + 1);
            summary.str(&schema.name);
            summary.str(&schema.encoding);
            summary.u32(schema.data.len() as u32);
            summary.extend_from_slice(&schema.data);
            summary.end_record(start);
        }
    }

    /// The summary's channel records.
    fn summarize_channels(&self, summary: &mut Vec<u8>) {
        for (i, channel) in self.channels.iter().enumerate() {
            let start = summary.begin_record(op::CHANNEL);
            summary.u16(i as u16 + 1);
            summary.u16(channel.schema_id);
            summary.str(&channel.topic);
            summary.str(&channel.message_encoding);
            summary.u32(0);
            summary.end_record(start);
        }
    }

    /// The summary's statistics record.
    fn summarize_statistics(&self, summary: &mut Vec<u8>) {
        let (message_start_time, message_end_time) = self.bounds.unwrap_or((0, 0));
        let start = summary.begin_record(op::STATISTICS);
        summary.u64(self.message_counts.iter().sum());
        summary.u16(self.schemas.len() as u16);
        summary.u32(self.channels.len() as u32);
        summary.u32(0);
        summary.u32(self.metadata_index.len() as u32);
        summary.u32(self.chunk_index.len() as u32);
        summary.u64(message_start_time);
        summary.u64(message_end_time);
        let with_messages = self.message_counts.iter().filter(|&&n| n > 0).count();
        summary.u32((with_messages * 10) as u32);
        for (i, &count) in self.message_counts.iter().enumerate() {
            if count > 0 {
                summary.u16(i as u16 + 1);
                summary.u64(count);
            }
        }
        summary.end_record(start);
    }

    /// The summary's chunk index records.
    fn summarize_chunk_index(&self, summary: &mut Vec<u8>) {
        let compression = self.codec_name();
        for entry in &self.chunk_index {
            let start = summary.begin_record(op::CHUNK_INDEX);
            summary.u64(entry.message_start_time);
            summary.u64(entry.message_end_time);
            summary.u64(entry.chunk_start_offset);
            summary.u64(entry.chunk_length);
            let with_index = entry
                .message_index_lengths
                .iter()
                .filter(|&&n| n > 0)
                .count();
            summary.u32((with_index * 10) as u32);
            let mut offset = entry.chunk_start_offset + entry.chunk_length;
            for (i, &length) in entry.message_index_lengths.iter().enumerate() {
                if length > 0 {
                    summary.u16(i as u16 + 1);
                    summary.u64(offset);
                    offset += u64::from(length);
                }
            }
            summary.u64(offset - entry.chunk_start_offset - entry.chunk_length);
            summary.str(compression);
            summary.u64(entry.compressed_size);
            summary.u64(entry.uncompressed_size);
            summary.end_record(start);
        }
    }

    /// The summary's metadata index records.
    fn summarize_metadata_index(&self, summary: &mut Vec<u8>) {
        for entry in &self.metadata_index {
            let start = summary.begin_record(op::METADATA_INDEX);
            summary.u64(entry.offset);
            summary.u64(entry.length);
            summary.str(&entry.name);
            summary.end_record(start);
        }
    }

    /// The data end, the summary and the footer: the file is complete after this. Later calls do nothing.
    pub fn finish(&mut self) -> io::Result<()> {
        if self.finished {
            return Ok(());
        }
        self.close_chunk()?;
        self.finished = true;
        let data_section_crc = self.out.crc.clone().finalize();
        let mut data_end = Vec::with_capacity(13);
        let start = data_end.begin_record(op::DATA_END);
        data_end.u32(data_section_crc);
        data_end.end_record(start);
        self.out.write_all(&data_end)?;

        let summary_start = self.out.position;
        let mut summary = Vec::new();
        // Each group's place in the summary, for the summary offsets; an empty group has none.
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let sections: [SummarySection<W>; 5] = [
            (op::SCHEMA, Self::summarize_schemas),
            (op::CHANNEL, Self::summarize_channels),
            (op::STATISTICS, Self::summarize_statistics),
            (op::CHUNK_INDEX, Self::summarize_chunk_index),
            (op::METADATA_INDEX, Self::summarize_metadata_index),
        ];
        for (opcode, write) in sections {
            let from = summary.len();
            write(self, &mut summary);
            if summary.len() > from {
                groups.push((
                    opcode,
                    summary_start + from as u64,
                    (summary.len() - from) as u64,
                ));
            }
        }
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, group_start, group_length) in groups {
            let start = summary.begin_record(op::SUMMARY_OFFSET);
            summary.u8(opcode);
            summary.u64(group_start);
            summary.u64(group_length);
            summary.end_record(start);
        }
        // The footer's CRC covers the summary and the footer up to the CRC itself.
        summary.u8(op::FOOTER);
        summary.u64(8 + 8 + 4);
        summary.u64(summary_start);
        summary.u64(summary_offset_start);
        let summary_crc = crc32fast::hash(&summary);
        summary.u32(summary_crc);
        summary.extend_from_slice(MAGIC);
        self.out.write_all(&summary)?;
        self.out.inner.flush()
    }
}

/// One group of the summary: its opcode, and what writes its records.
type SummarySection<W> = (u8, fn(&McapWriter<W>, &mut Vec<u8>));

impl<W: Write> Drop for McapWriter<W> {
    /// A writer dropped unfinished (an error on the supervisor's way out) still leaves a complete file, as the
    /// `mcap` crate's writer did.
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    fn file(codec: Codec, chunk_bytes: u64) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut writer =
                McapWriter::new(&mut out, "ros2", "armrt", codec, chunk_bytes).unwrap();
            let schema = writer
                .add_schema("a/msg/A", "ros2msg", b"float64 x")
                .unwrap();
            let a = writer.add_channel(schema, "/a", "cdr").unwrap();
            let b = writer.add_channel(schema, "/b", "cdr").unwrap();
            writer
                .write_metadata("run", &BTreeMap::from([("k".into(), "v".into())]))
                .unwrap();
            for i in 0..1000u64 {
                writer
                    .write_message(a, i as u32, i * 1000, i, &i.to_le_bytes())
                    .unwrap();
                if i % 3 == 0 {
                    writer
                        .write_message(b, i as u32, i * 1000, i, &[7; 40])
                        .unwrap();
                }
            }
            writer.finish().unwrap();
        }
        out
    }

    #[test]
    fn the_mcap_crate_reads_every_message_back_in_order_for_each_codec() {
        for codec in [Codec::None, Codec::Lz4, Codec::Zstd] {
            let bytes = file(codec, 4096);
            let messages: Vec<_> = mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| m.unwrap())
                .collect();
            assert_eq!(messages.len(), 1000 + 334, "{codec:?}");
            let a: Vec<u64> = messages
                .iter()
                .filter(|m| m.channel.topic == "/a")
                .map(|m| u64::from_le_bytes(m.data[..8].try_into().unwrap()))
                .collect();
            assert_eq!(a, (0..1000).collect::<Vec<_>>(), "{codec:?}");
        }
    }

    #[test]
    fn chunks_of_many_messages_read_back_whole_with_their_crcs_checked() {
        // 20 000 messages of 120 B in 1 MiB chunks.
        for codec in [Codec::Lz4, Codec::Zstd] {
            let mut out = Vec::new();
            {
                let mut writer =
                    McapWriter::new(&mut out, "ros2", "armrt", codec, 1 << 20).unwrap();
                let schema = writer
                    .add_schema("a/msg/A", "ros2msg", b"uint8[] x")
                    .unwrap();
                let a = writer.add_channel(schema, "/a", "cdr").unwrap();
                for i in 0..20_000u64 {
                    let mut data = [0u8; 120];
                    data[..8].copy_from_slice(&i.to_le_bytes());
                    data[8..].fill((i % 251) as u8);
                    writer.write_message(a, i as u32, i, i, &data).unwrap();
                }
                writer.finish().unwrap();
            }
            let summary = mcap::Summary::read(&out).unwrap().expect("a summary");
            assert!(summary.chunk_indexes.len() >= 3, "{codec:?}");
            // MessageStream checks each chunk's CRC of its decompressed records.
            let read: Vec<u64> = mcap::MessageStream::new(&out)
                .unwrap()
                .map(|m| u64::from_le_bytes(m.unwrap().data[..8].try_into().unwrap()))
                .collect();
            assert_eq!(read, (0..20_000).collect::<Vec<_>>(), "{codec:?}");
        }
    }

    #[test]
    fn the_summary_indexes_every_chunk_and_message_for_an_indexed_reader() {
        let bytes = file(Codec::Zstd, 4096);
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, 1334);
        assert_eq!(stats.channel_count, 2);
        assert_eq!(stats.metadata_count, 1);
        assert_eq!(stats.chunk_count as usize, summary.chunk_indexes.len());
        assert!(
            summary.chunk_indexes.len() > 5,
            "{}",
            summary.chunk_indexes.len()
        );
        assert_eq!(stats.message_end_time, 999_000);
        let mut indexed = 0;
        // The first chunk holds only the schemas and channels (the metadata after them closed it).
        for index in summary
            .chunk_indexes
            .iter()
            .filter(|i| !i.message_index_offsets.is_empty())
        {
            let offsets = summary.read_message_indexes(&bytes, index).unwrap();
            for (channel, entries) in offsets {
                for entry in entries {
                    let message = summary.seek_message(&bytes, index, &entry).unwrap();
                    assert_eq!(message.channel.id, channel.id);
                    assert_eq!(message.log_time, entry.log_time);
                    indexed += 1;
                }
            }
        }
        assert_eq!(indexed, 1334);
        assert_eq!(summary.metadata_indexes[0].name, "run");
    }

    #[test]
    fn the_crcs_are_the_ones_a_checking_reader_computes() {
        // The mcap crate's linear reader checks chunk CRCs and the data section's; a wrong one is an error.
        let bytes = file(Codec::None, 1 << 20);
        let records: Vec<_> = mcap::read::LinearReader::new(&bytes)
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        let data_end = records.iter().find_map(|r| match r {
            mcap::records::Record::DataEnd(end) => Some(end.data_section_crc),
            _ => None,
        });
        let end = bytes
            .windows(9)
            .rposition(|w| w[0] == op::DATA_END && w[1..] == 4u64.to_le_bytes())
            .unwrap();
        assert_eq!(data_end, Some(crc32fast::hash(&bytes[..end])));
        let chunk = records.iter().find_map(|r| match r {
            mcap::records::Record::Chunk { header, data } => Some((header.clone(), data.clone())),
            _ => None,
        });
        let (header, data) = chunk.unwrap();
        assert_eq!(header.uncompressed_crc, crc32fast::hash(&data));
        let _: Cow<[u8]> = data;
    }
}
