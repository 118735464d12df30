//! Reading a trajectory file back, complete or cut off.

use std::collections::HashMap;
use std::path::Path;

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::MAGIC;

use super::wire;
use super::{Channel, Result, TrajLogError, TrajMeta, TrajectoryFile};

/// Records (and decompressed chunks) above this size are refused unless the file itself is
/// larger, so a damaged length field cannot make the reader allocate without bound.
const RECORD_LIMIT: usize = 256 << 20;
/// Opcode, length and the three fields of a footer record.
const FOOTER_RECORD_LEN: usize = 1 + 8 + 20;

/// Reads a trajectory file written by [`TrajectoryWriter`](super::TrajectoryWriter).
///
/// The file is read linearly from the start, and every chunk's CRC is checked before any of
/// its messages is used. A complete file (with summary and footer) gives `complete: true`;
/// its data section CRC and message count are checked too. A file that was cut off (a killed
/// run: no footer) gives `complete: false` and every record up to its last complete chunk.
///
/// Errors: [`TrajLogError::NotMcap`] if the file is not MCAP; [`TrajLogError::Incomplete`] if it
/// was cut off before its `oclab` metadata; [`TrajLogError::MissingMetadata`] or
/// [`TrajLogError::BadMetadata`] if that record is missing or malformed;
/// [`TrajLogError::Corrupt`] if a file with a footer is damaged; [`TrajLogError::BadMessage`]
/// if a (checksummed) message is not a valid record for the metadata.
pub fn read_trajectories(path: &Path) -> Result<TrajectoryFile> {
    let buf = std::fs::read(path).map_err(|source| TrajLogError::Io {
        path: path.to_path_buf(),
        what: "cannot read the trajectory file",
        source,
    })?;
    if !buf.starts_with(MAGIC) {
        // A file cut within the magic bytes (or empty: killed before the first flush) is an
        // MCAP file that was cut off, not a foreign one.
        return Err(if MAGIC.starts_with(&buf) {
            TrajLogError::Incomplete {
                path: path.to_path_buf(),
            }
        } else {
            TrajLogError::NotMcap {
                path: path.to_path_buf(),
            }
        });
    }

    let mut scan = Scan::default();
    let stopped = scan.run(&buf).map_err(|e| e.into_error(path))?;
    let complete = stopped.is_none();
    if let Some(reason) = stopped {
        if has_footer(&buf) {
            return Err(TrajLogError::Corrupt {
                path: path.to_path_buf(),
                reason,
            });
        }
        // No footer: the file was cut off and `reason` only says where; keep what came before.
    }

    let meta = match scan.meta {
        Some(Ok(meta)) => meta,
        Some(Err(reason)) => {
            return Err(TrajLogError::BadMetadata {
                path: path.to_path_buf(),
                reason,
            })
        }
        None if complete => {
            return Err(TrajLogError::MissingMetadata {
                path: path.to_path_buf(),
            })
        }
        None => {
            return Err(TrajLogError::Incomplete {
                path: path.to_path_buf(),
            })
        }
    };
    if complete {
        if let Some(count) = scan.stats_message_count {
            if count != scan.message_count {
                return Err(TrajLogError::Corrupt {
                    path: path.to_path_buf(),
                    reason: format!(
                        "its statistics count {count} messages but its data section has {}",
                        scan.message_count
                    ),
                });
            }
        }
    }

    let records = scan
        .messages
        .into_iter()
        .map(|m| {
            wire::decode_message(&meta, &m.data)
                .map(|rec| (m.channel, rec))
                .map_err(|reason| TrajLogError::BadMessage {
                    path: path.to_path_buf(),
                    topic: m.channel.topic().to_string(),
                    sequence: m.sequence,
                    reason,
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(TrajectoryFile {
        meta,
        records,
        complete,
    })
}

/// Whether the file ends like a finished MCAP file: a footer record, then the magic bytes.
fn has_footer(buf: &[u8]) -> bool {
    let n = buf.len();
    if n < 2 * MAGIC.len() + FOOTER_RECORD_LEN || !buf.ends_with(MAGIC) {
        return false;
    }
    let footer = &buf[n - MAGIC.len() - FOOTER_RECORD_LEN..];
    footer[0] == op::FOOTER && footer[1..9] == 20u64.to_le_bytes()
}

/// A message kept for decoding once the metadata is known.
struct RawMessage {
    channel: Channel,
    sequence: u32,
    data: Vec<u8>,
}

/// A channel record as far as the reader cares: which of ours it is, if any.
struct ChannelInfo {
    topic: String,
    channel: Option<Channel>,
}

/// What a linear pass over the file collected.
#[derive(Default)]
struct Scan {
    meta: Option<std::result::Result<TrajMeta, String>>,
    channels: HashMap<u16, ChannelInfo>,
    messages: Vec<RawMessage>,
    /// Every message in the data section, including those on foreign topics.
    message_count: u64,
    stats_message_count: Option<u64>,
}

/// A format error that no cut-off can produce (it is in complete, checksummed records).
struct Fatal(String);

impl Fatal {
    fn into_error(self, path: &Path) -> TrajLogError {
        TrajLogError::Corrupt {
            path: path.to_path_buf(),
            reason: self.0,
        }
    }
}

impl Scan {
    /// Reads every record. `Ok(None)`: the file ended cleanly after its end magic.
    /// `Ok(Some(reason))`: reading stopped early (cut off, or damaged), and everything before
    /// the point where it stopped has been taken.
    fn run(&mut self, buf: &[u8]) -> std::result::Result<Option<String>, Fatal> {
        let options = LinearReaderOptions::default()
            // Whole chunks are checked before their records are seen, so a cut or damaged
            // chunk yields nothing rather than a prefix of possibly garbled records.
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true)
            .with_record_length_limit(RECORD_LIMIT.max(buf.len()));
        let mut reader = LinearReader::new_with_options(options);
        let mut rest = buf;
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // Inserting 0 bytes tells the reader the file has ended.
                    let n = need.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    match mcap::parse_record(opcode, data) {
                        Ok(record) => self.take(record)?,
                        Err(e) => return Ok(Some(format!("record 0x{opcode:02x}: {e}"))),
                    }
                }
                Err(e) => return Ok(Some(e.to_string())),
            }
        }
        Ok(None)
    }

    fn take(&mut self, record: Record<'_>) -> std::result::Result<(), Fatal> {
        match record {
            // The writer puts exactly one first; a later one would be another program's.
            Record::Metadata(m) if m.name == wire::META_NAME && self.meta.is_none() => {
                self.meta = Some(wire::meta_from_map(&m.metadata));
            }
            Record::Channel(c) => {
                if let Some(known) = self.channels.get(&c.id) {
                    // The summary repeats channels; a repeat must say the same.
                    if known.topic != c.topic {
                        return Err(Fatal(format!(
                            "channel {} is both {} and {}",
                            c.id, known.topic, c.topic
                        )));
                    }
                    return Ok(());
                }
                let channel = Channel::from_topic(&c.topic);
                if channel.is_some() && c.message_encoding != wire::MESSAGE_ENCODING {
                    return Err(Fatal(format!(
                        "channel {} has message encoding {:?}, expected {:?}",
                        c.topic,
                        c.message_encoding,
                        wire::MESSAGE_ENCODING
                    )));
                }
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: c.topic,
                        channel,
                    },
                );
            }
            Record::Message { header, data } => {
                self.message_count += 1;
                let Some(info) = self.channels.get(&header.channel_id) else {
                    return Err(Fatal(format!(
                        "message {} refers to channel {}, which was not declared before it",
                        header.sequence, header.channel_id
                    )));
                };
                // Messages on topics this version does not know are skipped.
                if let Some(channel) = info.channel {
                    self.messages.push(RawMessage {
                        channel,
                        sequence: header.sequence,
                        data: data.into_owned(),
                    });
                }
            }
            Record::Statistics(s) => self.stats_message_count = Some(s.message_count),
            _ => {}
        }
        Ok(())
    }
}
