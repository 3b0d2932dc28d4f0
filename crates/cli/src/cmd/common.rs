//! Options and helpers shared by the subcommands that read volumes.

use anyhow::{bail, Context, Result};
use grainbreak_volume::io::{read_volume_with_source, SpacingSource};
use grainbreak_volume::{units, AnyVolume, DType, Endian, RawSpec, ReadOptions};
use std::path::Path;

/// How to read an input volume: needed only for raw files (shape, type, byte order) or to
/// override the voxel size a file carries.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct InputArgs {
    /// Raw files: shape as ZxYxX voxels, e.g. 90x1400x1400.
    #[arg(long, value_name = "ZxYxX")]
    pub shape: Option<String>,
    /// Raw files: element type.
    #[arg(long, value_name = "u8|u16|u32|f32")]
    pub dtype: Option<String>,
    /// Raw files: byte order.
    #[arg(long, value_name = "little|big", default_value = "little")]
    pub endian: String,
    /// Raw files: bytes to skip before the voxels.
    #[arg(long, value_name = "BYTES", default_value_t = 0)]
    pub header_bytes: usize,
    /// Voxel size overriding the file's: metres or with a unit (20um, 0.02mm); one value or Z,Y,X.
    #[arg(long, value_name = "SIZE")]
    pub voxel_size: Option<String>,
}

impl InputArgs {
    pub fn read_options(&self) -> Result<ReadOptions> {
        let voxel_size_m = self
            .voxel_size
            .as_deref()
            .map(units::parse_voxel_size)
            .transpose()?;
        let raw = match (&self.shape, &self.dtype) {
            (Some(s), Some(d)) => Some(RawSpec {
                shape: units::parse_shape(s)?,
                dtype: DType::parse(d)
                    .with_context(|| format!("--dtype `{d}`: use u8, u16, u32 or f32"))?,
                endian: Endian::parse(&self.endian)
                    .with_context(|| format!("--endian `{}`: use little or big", self.endian))?,
                offset: self.header_bytes,
            }),
            (None, None) => None,
            _ => bail!("raw input needs both --shape ZxYxX and --dtype"),
        };
        Ok(ReadOptions { raw, voxel_size_m })
    }
}

/// Read a volume, warning on stderr when the file carried no voxel size.
pub fn load(path: &Path, args: &InputArgs) -> Result<(AnyVolume, SpacingSource)> {
    let opts = args.read_options()?;
    let (v, src) = read_volume_with_source(path, &opts)?;
    if src == SpacingSource::Missing {
        eprintln!(
            "warning: {} carries no voxel size; using 1 m per voxel. Pass --voxel-size (e.g. 20um) for physical results.",
            path.display()
        );
    }
    Ok((v, src))
}

/// Where `p` resolves to: through links when it exists, else its resolved folder plus its
/// name (an output that does not exist yet).
fn resolved(p: &Path) -> Option<std::path::PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Some(c);
    }
    let parent = match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.canonicalize().ok()?,
        _ => std::env::current_dir().ok()?,
    };
    Some(parent.join(p.file_name()?))
}

/// Refuse to run when an output is one of the inputs (directly, through a link, or with a
/// different spelling of the path): a command never overwrites or deletes what it reads.
/// An output folder that is an input folder's parent is refused too (folder outputs write
/// fixed names into it).
pub fn refuse_overwrite(inputs: &[&Path], outputs: &[&Path]) -> Result<()> {
    for o in outputs {
        let Some(ro) = resolved(o) else { continue };
        for i in inputs {
            let Some(ri) = resolved(i) else { continue };
            if ri == ro {
                bail!(
                    "output {} is the input {}: refusing to overwrite what this command reads; choose another output path",
                    o.display(),
                    i.display()
                );
            }
            if ri.starts_with(&ro) && ro.is_dir() && ri != ro && ri.is_dir() {
                bail!(
                    "output folder {} holds the input folder {}: choose another output path",
                    o.display(),
                    i.display()
                );
            }
        }
    }
    Ok(())
}

/// Whether two paths name the same file (after resolving links and spellings).
pub fn same_path(a: &Path, b: &Path) -> bool {
    matches!((resolved(a), resolved(b)), (Some(x), Some(y)) if x == y)
}

/// Refuse to run when an input lies inside `out_dir`, a folder whose file names the command
/// chooses (crush's summary.json, measure's grain_<label>.stl): the input could be one of them
/// and be replaced (`crush g.stl --out d --config d/summary.json` overwrote its own config).
pub fn refuse_inputs_inside(inputs: &[&Path], out_dir: &Path, flag: &str) -> Result<()> {
    let Some(ro) = resolved(out_dir) else {
        return Ok(());
    };
    for i in inputs {
        let Some(ri) = resolved(i) else { continue };
        if ri.starts_with(&ro) {
            bail!(
                "input {} is inside the output folder {} ({flag}), whose files this command \
                 writes: move the input or choose another {flag}",
                i.display(),
                out_dir.display()
            );
        }
    }
    Ok(())
}

/// Make sure `dir` can take a command's results before any work starts: it is a folder (made if
/// missing) in which a file can be created. Commands call this after validating their inputs
/// and parameters, so a bad flag leaves nothing behind and a long run never fails at the end on
/// an unwritable output.
pub fn prepare_out_dir(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("--out {} exists and is not a folder", dir.display());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating --out {}", dir.display()))?;
    let probe = dir.join(format!(".grainbreak-probe.{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("--out {} is not writable", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// `--threads` must be 1 to 8x the machine's cores (at least 64): every worker has its own
/// stack and the crusher's per-step loops hand work to all of them, so thousands of threads
/// only add start-up and hand-off cost (5000 ran for minutes on a 2-core machine).
pub fn check_threads(t: usize) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let max = (8 * cores).max(64);
    anyhow::ensure!(
        (1..=max).contains(&t),
        "--threads {t} is outside 1..={max} (8x the {cores} cores here, at least 64)"
    );
    Ok(())
}

/// Physical spacing printed for people, in micrometres.
pub fn spacing_um(s: [f64; 3]) -> String {
    format!(
        "{:.4} x {:.4} x {:.4} um (z, y, x)",
        s[0] * 1e6,
        s[1] * 1e6,
        s[2] * 1e6
    )
}

/// A progress bar on stderr (hidden when stderr is not a terminal or in --json mode).
pub fn progress(len: u64, msg: &str, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>12} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}

/// The grain sizing asked for by `--scale-to-d D` or `--scale-to-range LO,HI`.
pub fn mesh_scale(
    to_d: Option<&str>,
    to_range: Option<&str>,
) -> Result<grainbreak_study::mesh_input::MeshScale> {
    use grainbreak_study::mesh_input::MeshScale;
    match (to_d, to_range) {
        (Some(_), Some(_)) => bail!("give --scale-to-d or --scale-to-range, not both"),
        (Some(d), None) => Ok(MeshScale::ToD(
            units::parse_length_m(d).context("--scale-to-d")?,
        )),
        (None, Some(r)) => {
            let parts: Vec<&str> = r.split(',').map(str::trim).collect();
            let [lo, hi] = parts[..] else {
                bail!("--scale-to-range `{r}`: give two lengths, LO,HI (e.g. 1.2mm,1.8mm)")
            };
            let lo = units::parse_length_m(lo).context("--scale-to-range")?;
            let hi = units::parse_length_m(hi).context("--scale-to-range")?;
            MeshScale::range(lo, hi).map_err(|e| anyhow::anyhow!("--scale-to-range: {e}"))
        }
        (None, None) => Ok(MeshScale::AsRead),
    }
}

/// The command-line name of an option's value (`Method::Watershed` -> `watershed`), for
/// messages: one spelling, clap's.
pub trait ValueName {
    fn name(&self) -> String;
}

impl<T: clap::ValueEnum> ValueName for T {
    fn name(&self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}
