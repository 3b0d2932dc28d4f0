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
    /// Output file: .tif, .nrrd, .nii, .nii.gz, .raw, or a .zarr folder (OME-Zarr 0.5; a TIFF
    /// stack is streamed into it 32 slices at a time, so it may be larger than memory).
    pub output: PathBuf,
    #[command(flatten)]
    pub read: InputArgs,
    /// TIFF output compression.
    #[arg(long, value_enum, default_value_t = TiffCompression::None)]
    pub compression: TiffCompression,
    /// NRRD output without gzip.
    #[arg(long)]
    pub nrrd_raw: bool,
    /// Raw output byte order.
    #[arg(long, value_enum, default_value_t = Endian::Little)]
    pub out_endian: Endian,
}

pub fn run(a: Args) -> Result<()> {
    crate::cmd::common::refuse_overwrite(&[&a.input], &[&a.output])?;
    let is_zarr_out = a
        .output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("zarr"));
    let is_tiff_in = a.read.shape.is_none()
        && a.input.is_file()
        && matches!(
            grainbreak_volume::io::detect_format(&a.input, false),
            Ok(grainbreak_volume::io::Format::Tiff)
        );
    if is_zarr_out && is_tiff_in {
        // Streamed: one slab of 32 slices in memory at a time.
        let mut pages = grainbreak_volume::io::TiffPages::open(&a.input)?;
        let spacing = match &a.read.voxel_size {
            Some(s) => grainbreak_volume::units::parse_voxel_size(s)?,
            None => pages.spacing.unwrap_or_else(|| {
                eprintln!(
                    "warning: {} carries no voxel size; using 1 m per voxel. Pass --voxel-size.",
                    a.input.display()
                );
                [1.0; 3]
            }),
        };
        let (shape, dtype) = (pages.shape, pages.dtype);
        grainbreak_volume::io::zarr::write_zarr_from_slices(
            &a.output, shape, dtype, spacing, &mut pages,
        )
        .with_context(|| format!("writing {}", a.output.display()))?;
        eprintln!(
            "wrote {} ({}x{}x{} {}, z,y,x; streamed)",
            a.output.display(),
            shape[0],
            shape[1],
            shape[2],
            dtype
        );
        return Ok(());
    }
    let (v, _) = load(&a.input, &a.read)?;
    let o = WriteOptions {
        tiff_compression: a.compression,
        nrrd_raw: a.nrrd_raw,
        raw_endian: Some(a.out_endian),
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
