//! Writing a trajectory file.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapError, WriteOptions, Writer};

use super::wire;
use super::{Channel, Result, TrajLogError, TrajMeta, TrajectoryRecord};

/// A chunk is closed (and the file flushed) once its messages add up to this many bytes of JSON.
pub const CHUNK_TARGET_BYTES: usize = 64 * 1024;
/// A chunk is closed (and the file flushed) once it holds this many messages, so a killed run
/// loses at most this many iterates however small they are.
pub const CHUNK_MAX_MESSAGES: usize = 16;
/// Nanoseconds of `log_time` per demonstration or iteration index (1 ms).
const NS_PER_INDEX: u64 = 1_000_000;
/// The reader rejects records above 256 MiB (to bound what a damaged length can allocate); a
/// chunk holds at most [`CHUNK_TARGET_BYTES`] plus one message, so messages stay well below.
const MAX_MESSAGE_BYTES: usize = 128 << 20;
/// Bytes a message record adds to its data inside a chunk (opcode, length, header).
const MESSAGE_OVERHEAD: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// Writes a run's trajectories to an MCAP file (see the [module docs](super) for the format).
///
/// Call [`finish`](Self::finish) at the end to write the summary and see any error. A writer
/// dropped without `finish` still writes the summary, ignoring errors; a killed process leaves
/// a file without summary that [`read_trajectories`](super::read_trajectories) reads up to its
/// last complete chunk.
pub struct TrajectoryWriter {
    path: PathBuf,
    meta: TrajMeta,
    mcap: Writer<BufWriter<File>>,
    /// MCAP channel id, message count and last `log_time` of each [`Channel`] (by `as usize`).
    channel_ids: [u16; 3],
    sequences: [u32; 3],
    last_time: [Option<u64>; 3],
    /// What the open chunk holds, to decide when to close it.
    chunk_bytes: usize,
    chunk_messages: usize,
}

impl fmt::Debug for TrajectoryWriter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TrajectoryWriter")
            .field("path", &self.path)
            .field("meta", &self.meta)
            .field("sequences", &self.sequences)
            .finish_non_exhaustive()
    }
}

impl TrajectoryWriter {
    /// Creates (or truncates) the file at `path` and writes the MCAP header, the `oclab`
    /// metadata record, and a JSON Schema and channel for each of the three [`Channel`]s.
    ///
    /// The header and metadata are flushed to disk at once, so even a run killed before its
    /// first trajectory leaves a file whose metadata can be read.
    ///
    /// Fails with [`TrajLogError::InvalidMeta`] if a state or control name is empty or
    /// repeated (the names key the JSON rows), or with an I/O error.
    pub fn create(path: &Path, meta: &TrajMeta) -> Result<Self> {
        wire::validate_meta(meta).map_err(|reason| TrajLogError::InvalidMeta {
            path: path.to_path_buf(),
            reason,
        })?;
        let file = File::create(path).map_err(|source| TrajLogError::Io {
            path: path.to_path_buf(),
            what: "cannot create the trajectory file",
            source,
        })?;
        let write_err = |source| TrajLogError::Write {
            path: path.to_path_buf(),
            source,
        };
        let options = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            // Level 1, not zstd's default 3: its smaller tables are what each chunk's compressor
            // reset clears, and that reset was half the CPU of a short run (callgrind).
            .compression_level(1)
            // Chunks are small: worker threads would cost more than they save.
            .compression_threads(0)
            // No automatic chunk closing: `write` closes chunks itself so that it can flush
            // after each one.
            .chunk_size(None)
            .library(format!(
                "oclab-core/{} ({})",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let mut mcap = options.create(BufWriter::new(file)).map_err(write_err)?;
        mcap.write_metadata(&Metadata {
            name: wire::META_NAME.to_string(),
            metadata: wire::meta_to_map(meta),
        })
        .map_err(write_err)?;
        mcap.flush().map_err(write_err)?;

        let mut channel_ids = [0; 3];
        for channel in Channel::ALL {
            let schema = wire::json_schema(meta, channel).to_string();
            let schema_id = mcap
                .add_schema(
                    wire::schema_name(channel),
                    wire::SCHEMA_ENCODING,
                    schema.as_bytes(),
                )
                .map_err(write_err)?;
            channel_ids[channel as usize] = mcap
                .add_channel(
                    schema_id,
                    channel.topic(),
                    wire::MESSAGE_ENCODING,
                    &BTreeMap::new(),
                )
                .map_err(write_err)?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            meta: meta.clone(),
            mcap,
            channel_ids,
            sequences: [0; 3],
            last_time: [None; 3],
            chunk_bytes: 0,
            chunk_messages: 0,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The metadata the file was created with.
    pub fn meta(&self) -> &TrajMeta {
        &self.meta
    }

    /// Writes one trajectory to `channel`.
    ///
    /// Its `log_time` (= `publish_time`) is deterministic, in nanoseconds:
    /// - demonstrations and iterates: `index` × 1 ms, raised if need be to 1 ns after the
    ///   channel's previous message, so each channel's times strictly increase;
    /// - final: `index` × 1 ms, raised if need be to 1 ms after the latest message of any
    ///   channel, so it comes last on the timeline.
    ///
    /// The chunk is closed and the file flushed after a demonstration or a final trajectory,
    /// and after an iterate that brings the chunk to [`CHUNK_MAX_MESSAGES`] messages or
    /// [`CHUNK_TARGET_BYTES`] bytes.
    ///
    /// Fails with [`TrajLogError::InvalidRecord`], writing nothing, if `t` and `x` differ in
    /// length or a row of `x`, `u` or `costate` does not have one value per state or control
    /// name. The counts of `u` (T) and `costate` (λ_1..λ_T) are the caller's convention and are
    /// not checked.
    pub fn write(&mut self, channel: Channel, rec: &TrajectoryRecord) -> Result<()> {
        let invalid = |reason: String| TrajLogError::InvalidRecord {
            path: self.path.clone(),
            channel,
            index: rec.index,
            reason,
        };
        wire::validate_record(&self.meta, rec).map_err(invalid)?;
        let data = wire::encode_message(&self.meta, rec)
            .map_err(|e| invalid(format!("cannot encode it as JSON: {e}")))?;
        if data.len() > MAX_MESSAGE_BYTES {
            return Err(invalid(format!(
                "its JSON takes {} bytes, more than the {MAX_MESSAGE_BYTES} a message may have",
                data.len()
            )));
        }

        let k = channel as usize;
        let time = self.log_time(channel, rec.index);
        let header = MessageHeader {
            channel_id: self.channel_ids[k],
            sequence: self.sequences[k],
            log_time: time,
            publish_time: time,
        };
        self.mcap
            .write_to_known_channel(&header, &data)
            .map_err(|e| self.write_error(e))?;
        self.sequences[k] = self.sequences[k].wrapping_add(1);
        self.last_time[k] = Some(time);
        self.chunk_bytes += data.len() + MESSAGE_OVERHEAD;
        self.chunk_messages += 1;

        if channel != Channel::Iterate
            || self.chunk_bytes >= CHUNK_TARGET_BYTES
            || self.chunk_messages >= CHUNK_MAX_MESSAGES
        {
            // Closes the chunk and flushes the BufWriter: everything so far survives a kill.
            self.mcap.flush().map_err(|e| self.write_error(e))?;
            self.chunk_bytes = 0;
            self.chunk_messages = 0;
        }
        Ok(())
    }

    /// Closes the last chunk, writes the summary (schemas, channels, statistics, chunk and
    /// metadata indexes) and the footer, and syncs the file to disk.
    pub fn finish(self) -> Result<()> {
        let TrajectoryWriter { path, mut mcap, .. } = self;
        mcap.finish().map_err(|source| TrajLogError::Write {
            path: path.clone(),
            source,
        })?;
        let file = mcap
            .into_inner()
            .into_inner()
            .map_err(|e| TrajLogError::Io {
                path: path.clone(),
                what: "cannot write the end of the trajectory file",
                source: e.into_error(),
            })?;
        file.sync_all().map_err(|source| TrajLogError::Io {
            path,
            what: "cannot sync the trajectory file to disk",
            source,
        })
    }

    fn log_time(&self, channel: Channel, index: u64) -> u64 {
        let base = index.saturating_mul(NS_PER_INDEX);
        let floor = match channel {
            Channel::Demonstration | Channel::Iterate => {
                self.last_time[channel as usize].map(|t| t.saturating_add(1))
            }
            Channel::Final => self
                .last_time
                .iter()
                .flatten()
                .max()
                .map(|t| t.saturating_add(NS_PER_INDEX)),
        };
        base.max(floor.unwrap_or(0))
    }

    fn write_error(&self, source: McapError) -> TrajLogError {
        TrajLogError::Write {
            path: self.path.clone(),
            source,
        }
    }
}
