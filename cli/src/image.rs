//! Image files: 8-bit RGB PNG (`png`) and animated GIF (`gif`), written atomically.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::output::{write_with, OutputFile};

fn invalid_input(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

fn check_size(what: &str, width: usize, height: usize) -> io::Result<()> {
    if width == 0 || height == 0 || width > u16::MAX as usize || height > u16::MAX as usize {
        return Err(invalid_input(format!(
            "{what}: image size {width}x{height} must be between 1 and 65535 per side"
        )));
    }
    Ok(())
}

fn check_rgb8(what: &str, width: usize, height: usize, rgb8: &[u8]) -> io::Result<()> {
    check_size(what, width, height)?;
    if rgb8.len() != width * height * 3 {
        return Err(invalid_input(format!(
            "{what}: expected {} RGB bytes for {width}x{height}, got {}",
            width * height * 3,
            rgb8.len()
        )));
    }
    Ok(())
}

/// Encodes an 8-bit RGB PNG (`rgb8` rows top to bottom) to any writer.
pub fn encode_png<W: Write>(w: W, width: usize, height: usize, rgb8: &[u8]) -> io::Result<()> {
    check_rgb8("png", width, height, rgb8)?;
    let mut enc = png::Encoder::new(w, width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(rgb8)?;
    w.finish()?;
    Ok(())
}

/// Writes an 8-bit RGB PNG (`rgb8` rows top to bottom) to `path`, atomically.
pub fn write_png(path: impl AsRef<Path>, width: usize, height: usize, rgb8: &[u8]) -> Result<()> {
    write_with(path, |w| encode_png(w, width, height, rgb8))
}

fn gif_err(e: gif::EncodingError) -> io::Error {
    match e {
        gif::EncodingError::Io(e) => e,
        other => io::Error::other(other.to_string()),
    }
}

/// An animated GIF, looping forever, written one RGB frame at a time. Each frame gets its own
/// 256-colour palette (NeuQuant, `gif::Frame::from_rgb_speed`). [`GifWriter::create`] writes a
/// file atomically ([`GifWriter::commit`] puts it in place); [`GifWriter::new`] any writer.
pub struct GifWriter<W: Write> {
    encoder: gif::Encoder<W>,
    width: u16,
    height: u16,
    delay_cs: u16,
    speed: i32,
    frames: usize,
}

impl<W: Write> std::fmt::Debug for GifWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GifWriter")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("delay_cs", &self.delay_cs)
            .field("speed", &self.speed)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

/// Default NeuQuant speed of [`GifWriter`] (1 = best, 30 = fastest).
pub const GIF_SPEED: i32 = 20;

impl GifWriter<OutputFile> {
    /// Starts the GIF file `path`; `delay_cs` is the frame time in hundredths of a second.
    pub fn create(
        path: impl AsRef<Path>,
        width: usize,
        height: usize,
        delay_cs: u16,
    ) -> Result<Self> {
        let path = path.as_ref();
        let file = OutputFile::create(path)?;
        Self::new(file, width, height, delay_cs)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Writes the trailer and puts the file in place. Returns its path.
    pub fn commit(self) -> Result<PathBuf> {
        let path = self.encoder.get_ref().path().to_path_buf();
        let file = self
            .finish()
            .with_context(|| format!("cannot write {}", path.display()))?;
        file.commit()
    }
}

impl<W: Write> GifWriter<W> {
    /// Starts a GIF on any writer.
    pub fn new(writer: W, width: usize, height: usize, delay_cs: u16) -> io::Result<Self> {
        check_size("gif", width, height)?;
        let mut encoder =
            gif::Encoder::new(writer, width as u16, height as u16, &[]).map_err(gif_err)?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        Ok(Self {
            encoder,
            width: width as u16,
            height: height as u16,
            delay_cs,
            speed: GIF_SPEED,
            frames: 0,
        })
    }

    /// Sets the NeuQuant speed (clamped to 1..=30) for the following frames.
    pub fn set_speed(&mut self, speed: i32) {
        self.speed = speed.clamp(1, 30);
    }

    /// Appends one frame (`width * height * 3` bytes, rows top to bottom).
    pub fn add_frame(&mut self, rgb8: &[u8]) -> io::Result<()> {
        check_rgb8("gif frame", self.width as usize, self.height as usize, rgb8)?;
        let mut frame = gif::Frame::from_rgb_speed(self.width, self.height, rgb8, self.speed);
        frame.delay = self.delay_cs;
        self.encoder.write_frame(&frame).map_err(gif_err)?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Writes the trailer, flushes and returns the writer.
    pub fn finish(self) -> io::Result<W> {
        let mut w = self.encoder.into_inner()?;
        w.flush()?;
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::File;

    #[test]
    fn png_and_gif_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (37, 21);
        let img: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 256) as u8).collect();
        let png_path = dir.path().join("a.png");
        write_png(&png_path, w, h, &img).unwrap();
        let dec = png::Decoder::new(File::open(&png_path).unwrap());
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (w as u32, h as u32));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(&buf[..info.buffer_size()], &img[..]);
        let before = std::fs::read(&png_path).unwrap();
        assert!(write_png(&png_path, w, h, &img[1..]).is_err());
        assert_eq!(
            std::fs::read(&png_path).unwrap(),
            before,
            "failed write kept the old file"
        );

        let gif_path = dir.path().join("a.gif");
        let mut g = GifWriter::create(&gif_path, w, h, 4).unwrap();
        for f in 0..5u8 {
            let frame: Vec<u8> = img.iter().map(|v| v.wrapping_add(f * 40)).collect();
            g.add_frame(&frame).unwrap();
        }
        assert!(g.add_frame(&img[3..]).is_err());
        assert_eq!(g.frames(), 5);
        assert!(!gif_path.exists(), "nothing in place before commit");
        assert_eq!(g.commit().unwrap(), gif_path);
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(File::open(&gif_path).unwrap()).unwrap();
        assert_eq!((dec.width(), dec.height()), (w as u16, h as u16));
        let mut count = 0;
        while let Some(frame) = dec.read_next_frame().unwrap() {
            assert_eq!((frame.width, frame.height), (w as u16, h as u16));
            assert_eq!(frame.delay, 4);
            count += 1;
        }
        assert_eq!(count, 5);

        // A GIF abandoned halfway leaves nothing.
        let partial = dir.path().join("b.gif");
        let mut g = GifWriter::create(&partial, w, h, 4).unwrap();
        g.add_frame(&img).unwrap();
        drop(g);
        assert!(!partial.exists());
        let mut names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["a.gif", "a.png"]);
    }
}
