//! `grainbreak convert`: between volume formats, keeping type and voxel size.

use super::common::{load, InputArgs};
use anyhow::{Context, Result};
use grainbreak_volume::io::{write_volume_with, TiffCompression, WriteOptions};
use grainbreak_volume::Endian;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Input volume (TIFF, slice directory, NRRD, NIfTI, PNG, raw with --shape/--dtype).
    pub input: PathBuf,
    /// Output file: .tif, .nrrd, .nii, .nii.gz or .raw.
    pub output: PathBuf,
    #[command(flatten)]
    pub read: InputArgs,
    /// TIFF output compression.
    #[arg(long, default_value = "none", value_parser = ["none", "lzw", "deflate"])]
    pub compression: String,
    /// NRRD output without gzip.
    #[arg(long)]
    pub nrrd_raw: bool,
    /// Raw output byte order.
    #[arg(long, default_value = "little", value_parser = ["little", "big"])]
    pub out_endian: String,
}

pub fn run(a: Args) -> Result<()> {
    crate::cmd::common::refuse_overwrite(&[&a.input], &[&a.output])?;
    let (v, _) = load(&a.input, &a.read)?;
    let o = WriteOptions {
        tiff_compression: match a.compression.as_str() {
            "lzw" => TiffCompression::Lzw,
            "deflate" => TiffCompression::Deflate,
            _ => TiffCompression::None,
        },
        nrrd_raw: a.nrrd_raw,
        raw_endian: Endian::parse(&a.out_endian),
    };
    write_volume_with(&a.output, &v, &o)
        .with_context(|| format!("writing {}", a.output.display()))?;
    let s = v.shape();
    eprintln!(
        "wrote {} ({}x{}x{} {}, z,y,x)",
        a.output.display(),
        s[0],
        s[1],
        s[2],
        v.dtype()
    );
    Ok(())
}
