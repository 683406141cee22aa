//! A run's TensorBoard stream (`RUN_DIR/tb/`) as a mirror of its `metrics.csv`: every column
//! of every line, at the line's step, as the line's own decimal read back (so the points equal
//! the file's, to float32). On open the directory is rewritten from the metrics file, which a
//! resume has already cut back to its checkpoint's step: points a killed process logged after
//! that checkpoint are dropped with the file's lines, and no step appears twice.
use std::path::Path;

use tch::Device;

use super::TrainError;
use crate::config::Precision;
use crate::runs::metrics_header;
use crate::tensorboard::EventWriter;

pub(super) fn err(run_dir: &Path, e: std::io::Error) -> TrainError {
    TrainError::NotWritable { run_dir: run_dir.to_path_buf(), message: format!("tb/: {e}") }
}

/// A fresh darl stream in `RUN_DIR/tb/` holding the resolved config and the provenance as text
/// (step 0) and every line of `metrics` (already cut back to the start step). darl's earlier
/// event files there are replaced; any other file in `tb/` is left alone.
pub(super) fn open(
    run_dir: &Path,
    cfg_yaml: &str,
    metrics: &Path,
    device: Device,
    precision: Precision,
) -> Result<EventWriter, TrainError> {
    let dir = run_dir.join("tb");
    EventWriter::remove_darl_streams(&dir).map_err(|e| err(run_dir, e))?;
    let mut tb = EventWriter::create(&dir).map_err(|e| err(run_dir, e))?;
    let prov = crate::provenance::Provenance::here(device, precision).with_config(cfg_yaml);
    let prov = serde_json::to_string_pretty(&prov).unwrap_or_default();
    let text = std::fs::read_to_string(metrics).map_err(|e| TrainError::NotWritable {
        run_dir: run_dir.to_path_buf(),
        message: format!("metrics.csv: {e}"),
    })?;
    (|| {
        tb.text("config", 0, &format!("```yaml\n{cfg_yaml}```"))?;
        tb.text("provenance", 0, &format!("```json\n{prov}\n```"))?;
        for line in text.lines().skip(1) {
            mirror_line(&mut tb, line)?;
        }
        tb.flush()
    })()
    .map_err(|e| err(run_dir, e))?;
    Ok(tb)
}

/// The scalars of one `metrics.csv` line (columns of [`metrics_header`]), then a flush.
pub(super) fn mirror_line(tb: &mut EventWriter, line: &str) -> std::io::Result<()> {
    crate::tensorboard::mirror_csv_line(tb, metrics_header(), line)
}

/// With TensorBoard off (`--no-tensorboard`), a stream an earlier session left in `RUN_DIR/tb/`
/// would stop at an earlier step while the run goes on: it is removed, and said.
pub(super) fn remove_stale(run_dir: &Path) -> Result<(), TrainError> {
    let dir = run_dir.join("tb");
    let n = EventWriter::remove_darl_streams(&dir).map_err(|e| err(run_dir, e))?;
    if n > 0 {
        eprintln!(
            "darl: TensorBoard is off for this run: removed its stale stream in {} ({n} event file(s) that stopped at an earlier step)",
            dir.display()
        );
    }
    Ok(())
}

/// Whether `RUN_DIR/tb/` can take a new event file (made if missing), checked by writing and
/// removing a probe file; the error names tb/ and the cause.
pub(super) fn check_writable(run_dir: &Path) -> Result<(), TrainError> {
    let dir = run_dir.join("tb");
    let probe = dir.join(format!(".darl-probe-{}", std::process::id()));
    (|| {
        std::fs::create_dir_all(&dir)?;
        std::fs::write(&probe, b"")?;
        std::fs::remove_file(&probe)
    })()
    .map_err(|e| err(run_dir, e))
}
