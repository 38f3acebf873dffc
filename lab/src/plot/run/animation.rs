//! `<run>-animation.gif` and `<run>-animation.png` (APNG): the whole run, frame by frame.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::{Panel, PlotArgs, RunData, de, draw_panel};

/// Frame size, pixels.
const W: u32 = 400;
const H: u32 = 420;
/// The palette index of the pixels a frame leaves as they were.
const TRANSPARENT: u8 = 255;

/// The whole run as an animated GIF and the same frames as an APNG beside it (`.png`; real
/// time, at most ~40 frames); returns both paths. The frames share one
/// palette (the 255 most frequent colours; anti-aliasing shades map to the nearest), and each
/// frame after the first stores only the rectangle that changed, with unchanged pixels
/// transparent: a few hundred kilobytes for a 25-robot run.
pub fn animate(d: &RunData, path: &Path, args: &PlotArgs) -> Result<Vec<PathBuf>> {
    let frames = d.pos.len();
    let stride = frames.div_ceil(40).max(1);
    let delay_ms = ((stride as f64 * d.dt * 1000.0).round() as u32).max(20);
    let mut ks: Vec<usize> = (0..frames).step_by(stride).collect();
    if ks.last() != Some(&(frames - 1)) {
        ks.push(frames - 1);
    }
    let images = ks
        .iter()
        .map(|&k| render_frame(d, k, args))
        .collect::<Result<Vec<_>>>()?;
    let mut palette = Palette::new(&images);
    let flat = palette.flat();

    let file = runlog::output::create_regular(path)
        .with_context(|| format!("creating {}", path.display()))?;
    let mut enc =
        gif::Encoder::new(std::io::BufWriter::new(file), W as u16, H as u16, &flat).map_err(de)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(de)?;
    let mut prev: Option<Vec<u8>> = None;
    let mut apng_frames: Vec<(Vec<u8>, u32)> = Vec::with_capacity(images.len());
    let n_frames = images.len();
    for (i, img) in images.iter().enumerate() {
        let idx: Vec<u8> = img
            .chunks_exact(3)
            .map(|px| palette.index([px[0], px[1], px[2]]))
            .collect();
        let mut frame = gif_frame(&idx, prev.as_deref());
        // Hold the last frame for about a second.
        let hold = if i + 1 == n_frames { 1000 } else { 0 };
        frame.delay = ((delay_ms + hold + 5) / 10) as u16;
        enc.write_frame(&frame).map_err(de)?;
        apng_frames.push((idx.clone(), delay_ms + hold));
        prev = Some(idx);
    }
    drop(enc);
    let apng = path.with_extension("png");
    write_apng(&apng, W, H, &flat, &apng_frames)?;
    Ok(vec![path.to_path_buf(), apng])
}

/// Frame `k` of the run as RGB pixels.
fn render_frame(d: &RunData, k: usize, args: &PlotArgs) -> Result<Vec<u8>> {
    let mut rgb = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(de)?;
        let caption = format!(
            "{} {} p={} seed {}  t = {:.1} s",
            d.name,
            d.method,
            d.players,
            d.seed,
            k as f64 * d.dt
        );
        draw_panel(
            &root,
            d,
            k,
            &Panel {
                caption: &caption,
                ego: args.ego,
                trace: args.trace,
                font: 15,
            },
        )?;
        root.present().map_err(de)?;
    }
    Ok(rgb)
}

/// One palette for all frames: the most frequent colours; every other colour maps to the
/// nearest of them (remembered, since a frame repeats its few colours many times).
struct Palette {
    colors: Vec<[u8; 3]>,
    lut: HashMap<[u8; 3], u8>,
}

impl Palette {
    fn new(images: &[Vec<u8>]) -> Self {
        let mut hist: HashMap<[u8; 3], u64> = HashMap::new();
        for img in images {
            for px in img.chunks_exact(3) {
                *hist.entry([px[0], px[1], px[2]]).or_insert(0) += 1;
            }
        }
        let mut colors: Vec<([u8; 3], u64)> = hist.into_iter().collect();
        colors.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        Palette {
            colors: colors.iter().take(255).map(|c| c.0).collect(),
            lut: HashMap::new(),
        }
    }

    /// The palette as RGB triples, padded to 256 entries.
    fn flat(&self) -> Vec<u8> {
        let mut flat: Vec<u8> = self.colors.iter().flatten().copied().collect();
        flat.resize(256 * 3, 0);
        flat
    }

    fn index(&mut self, c: [u8; 3]) -> u8 {
        let colors = &self.colors;
        *self.lut.entry(c).or_insert_with(|| {
            let dist = |p: &[u8; 3]| -> i32 {
                (0..3)
                    .map(|a| (i32::from(p[a]) - i32::from(c[a])).pow(2))
                    .sum()
            };
            colors
                .iter()
                .enumerate()
                .min_by_key(|(_, p)| dist(p))
                .map_or(0, |(i, _)| i as u8)
        })
    }
}

/// The GIF frame of the palette indices `idx`: the whole image first, then only the
/// rectangle that changed since `prev`, unchanged pixels transparent.
fn gif_frame(idx: &[u8], prev: Option<&[u8]>) -> gif::Frame<'static> {
    let (x0, y0, x1, y1) = match prev {
        None => (0, 0, W - 1, H - 1),
        Some(p) => changed_box(idx, p),
    };
    let mut buf = Vec::with_capacity(((x1 - x0 + 1) * (y1 - y0 + 1)) as usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let o = (y * W + x) as usize;
            let same = prev.is_some_and(|p| p[o] == idx[o]);
            buf.push(if same { TRANSPARENT } else { idx[o] });
        }
    }
    gif::Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: (x1 - x0 + 1) as u16,
        height: (y1 - y0 + 1) as u16,
        buffer: std::borrow::Cow::Owned(buf),
        transparent: prev.is_some().then_some(TRANSPARENT),
        dispose: gif::DisposalMethod::Keep,
        ..gif::Frame::default()
    }
}

/// Bounding box (x0, y0, x1, y1) of the pixels whose palette index differs between `idx`
/// and `prev`; one pixel at the origin when none does (a GIF frame cannot be empty).
fn changed_box(idx: &[u8], prev: &[u8]) -> (u32, u32, u32, u32) {
    let mut b = (W, H, 0, 0);
    for y in 0..H {
        for x in 0..W {
            let o = (y * W + x) as usize;
            if idx[o] != prev[o] {
                b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
            }
        }
    }
    if b.0 > b.2 { (0, 0, 0, 0) } else { b }
}

/// The same frames as an animated PNG (APNG, palette colour, full frames; browsers and most
/// image viewers play it, others show the first frame).
fn write_apng(
    path: &Path,
    w: u32,
    h: u32,
    palette: &[u8],
    frames: &[(Vec<u8>, u32)],
) -> Result<()> {
    let file = runlog::output::create_regular(path)
        .with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette.to_vec());
    let n = u32::try_from(frames.len()).context("too many frames")?;
    enc.set_animated(n, 0).map_err(de)?;
    let mut writer = enc.write_header().map_err(de)?;
    for (idx, delay_ms) in frames {
        writer
            .set_frame_delay(u16::try_from(*delay_ms).unwrap_or(u16::MAX), 1000)
            .map_err(de)?;
        writer.write_image_data(idx).map_err(de)?;
    }
    writer.finish().map_err(de)?;
    Ok(())
}
