//! TensorBoard event files: scalars and text in TensorBoard's own record format, written by
//! `train` (one stream per run directory, `RUN_DIR/tb/`) and `collect` (the SAC run's).
//!
//! The format is small and fixed: a file is a sequence of TFRecords (little-endian u64 length,
//! its masked CRC-32C, the bytes, their masked CRC-32C), each an `Event` protobuf (TensorFlow's
//! `event.proto`: wall_time = 1, step = 2, file_version = 3, summary = 5; `summary.proto`:
//! Value.tag = 1, simple_value = 2, tensor = 8, metadata = 9). It is written here by hand
//! rather than through a crate (the reason is in `docs/DEVIATIONS.md`), and read back in the
//! tests by the real `tensorboard` package's `EventAccumulator`.
use std::io::Write;
use std::path::{Path, PathBuf};

/// An open event file.
pub struct EventWriter {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (created), named as TensorBoard expects
    /// (`events.out.tfevents.<secs>.<host>.<pid>`), starting with the file-version event.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
        let host: String = host.trim().chars().filter(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
        let path = dir.join(format!("events.out.tfevents.{secs}.{host}.{}.darl", std::process::id()));
        let file = std::fs::OpenOptions::new().create_new(true).write(true).open(&path)?;
        let mut w = EventWriter { file: std::io::BufWriter::new(file), path };
        let mut ev = event_header(0);
        string_field(&mut ev, 3, b"brain.Event:2");
        w.record(&ev)?;
        Ok(w)
    }

    /// Whether `name` is an event file darl wrote (`events.out.tfevents.<secs>.<host>.<pid>.darl`).
    pub fn is_darl_stream(name: &str) -> bool {
        name.starts_with("events.out.tfevents.") && name.ends_with(".darl")
    }

    /// Removes darl's own event files from `dir` (a missing dir holds none), leaving anything
    /// else there alone; returns how many it removed.
    pub fn remove_darl_streams(dir: &Path) -> std::io::Result<usize> {
        let entries = match std::fs::read_dir(dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
            Err(e) => return Err(e),
        };
        let mut n = 0;
        for e in entries {
            let e = e?;
            if e.file_type()?.is_file() && Self::is_darl_stream(&e.file_name().to_string_lossy()) {
                std::fs::remove_file(e.path())?;
                n += 1;
            }
        }
        Ok(n)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One scalar (TensorBoard's `simple_value`, float32) at `step`.
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> std::io::Result<()> {
        let mut v = Vec::new();
        string_field(&mut v, 1, tag.as_bytes());
        key(&mut v, 2, 5);
        v.extend_from_slice(&(value as f32).to_le_bytes());
        self.summary(step, &v)
    }

    /// One text summary (the text plugin's string tensor) at `step`.
    pub fn text(&mut self, tag: &str, step: u64, text: &str) -> std::io::Result<()> {
        let mut plugin = Vec::new();
        string_field(&mut plugin, 1, b"text"); // PluginData.plugin_name
        let mut meta = Vec::new();
        bytes_field(&mut meta, 1, &plugin); // SummaryMetadata.plugin_data
        let mut tensor = Vec::new();
        key(&mut tensor, 1, 0);
        varint(&mut tensor, 7); // dtype: DT_STRING
        bytes_field(&mut tensor, 2, &[]); // tensor_shape: a scalar
        bytes_field(&mut tensor, 8, text.as_bytes()); // string_val
        let mut v = Vec::new();
        string_field(&mut v, 1, tag.as_bytes());
        bytes_field(&mut v, 8, &tensor);
        bytes_field(&mut v, 9, &meta);
        self.summary(step, &v)
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }

    fn summary(&mut self, step: u64, value: &[u8]) -> std::io::Result<()> {
        let mut summary = Vec::new();
        bytes_field(&mut summary, 1, value); // Summary.value
        let mut ev = event_header(step);
        bytes_field(&mut ev, 5, &summary); // Event.summary
        self.record(&ev)
    }

    /// One TFRecord: length, masked CRC of the length, data, masked CRC of the data.
    fn record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.file.write_all(&len)?;
        self.file.write_all(&masked_crc(&len).to_le_bytes())?;
        self.file.write_all(data)?;
        self.file.write_all(&masked_crc(data).to_le_bytes())
    }
}

/// The scalars of one line of a CSV whose first column is the step: each other column of
/// `header`, under its name, as the line's own decimal read back (so the points equal the
/// file's, to float32); empty fields are absent values and write nothing; a line without a
/// step (torn) writes nothing. Then a flush.
pub fn mirror_csv_line(tb: &mut EventWriter, header: &str, line: &str) -> std::io::Result<()> {
    let mut fields = line.trim_end().split(',');
    let Some(step) = fields.next().and_then(|s| s.parse::<u64>().ok()) else {
        return Ok(());
    };
    for (name, field) in header.split(',').skip(1).zip(fields) {
        if let Ok(v) = field.parse::<f64>() {
            tb.scalar(name, step, v)?;
        }
    }
    tb.flush()
}

/// An `Event` with its wall time (field 1, double) and step (field 2, int64).
fn event_header(step: u64) -> Vec<u8> {
    let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    let mut ev = Vec::new();
    key(&mut ev, 1, 1);
    ev.extend_from_slice(&wall.to_le_bytes());
    key(&mut ev, 2, 0);
    varint(&mut ev, step);
    ev
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u64, wire: u64) {
    varint(out, (field << 3) | wire);
}

fn bytes_field(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn string_field(out: &mut Vec<u8>, field: u64, s: &[u8]) {
    bytes_field(out, field, s);
}

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), bitwise.
fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0x82F6_3B78 } else { crc >> 1 };
        }
    }
    !crc
}

/// TFRecord's masked CRC: rotate right by 15 and add a constant.
fn masked_crc(data: &[u8]) -> u32 {
    crc32c(data).rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_values() {
        // RFC 3720 B.4 / the CRC catalogue: CRC-32C("123456789") = 0xE3069283; 32 zero bytes
        // give 0x8A9136AA.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
    }

    #[test]
    fn varints_encode_like_protobuf() {
        let enc = |v| {
            let mut o = Vec::new();
            varint(&mut o, v);
            o
        };
        assert_eq!(enc(1), vec![1]);
        assert_eq!(enc(150), vec![0x96, 0x01]);
        assert_eq!(enc(300), vec![0xac, 0x02]);
    }

    #[test]
    fn records_are_framed_with_their_lengths_and_checksums() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.scalar("loss", 7, 0.5).unwrap();
        w.flush().unwrap();
        let bytes = std::fs::read(w.path()).unwrap();
        let mut at = 0;
        let mut records = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()), masked_crc(&bytes[at..at + 8]));
            let data = &bytes[at + 12..at + 12 + len];
            assert_eq!(u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap()), masked_crc(data));
            at += 16 + len;
            records += 1;
        }
        assert_eq!((records, at), (2, bytes.len()));
        assert!(w.path().file_name().unwrap().to_string_lossy().starts_with("events.out.tfevents."));
    }
}
