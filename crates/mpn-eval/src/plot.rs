//! PNG plots: plotters draws into an RGB buffer that `image` encodes. Text uses the DejaVu
//! Sans font shipped in `assets/fonts`, so no system fonts or C libraries are needed.
//! Every picture is written atomically, in the format its name's extension says.

use std::path::Path;
use std::sync::Once;

use image::RgbImage;
use plotters::prelude::*;

use crate::{EvalError, Result};

/// The font file every figure uses (`assets/fonts/DejaVuSans.ttf`).
pub(crate) const FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

static FONT: Once = Once::new();

/// Registers the bundled font for plotters' `sans-serif` family (once per process).
fn register_font() {
    FONT.call_once(|| {
        // A failure only loses text on plots; the plot itself is still drawn.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES);
    });
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Picture formats the figures are written in (the `image` crate is built with these
/// codecs only), by file extension.
pub const PICTURE_EXTENSIONS: [&str; 2] = ["png", "gif"];

/// Checks that `path` names a `.{ext}` file (case-insensitive), so a picture is never
/// written under a name that promises another format (`scene.jpg` holding PNG bytes).
pub fn check_extension(path: &Path, ext: &str) -> Result<()> {
    let got = path.extension().and_then(|e| e.to_str());
    if got.is_some_and(|g| g.eq_ignore_ascii_case(ext)) {
        return Ok(());
    }
    let what = match got {
        Some(g) => format!("a .{g} name"),
        None => "no extension".to_string(),
    };
    Err(EvalError::InvalidArgument {
        what: "path",
        message: format!(
            "{}: this picture is written as {}, but the file has {what}; name it *.{ext} \
             (picture formats: {})",
            path.display(),
            ext.to_uppercase(),
            PICTURE_EXTENSIONS.map(|e| format!(".{e}")).join(", ")
        ),
    })
}

/// Encodes `img` as PNG and writes it to `path` atomically (the name must end in `.png`).
pub fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    check_extension(path, "png")?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| plot_error(path, e))?;
    mpn_data::atomic::write_atomic(path, &png)?;
    Ok(())
}

/// Draws with `draw` on a `w × h` canvas and writes a PNG atomically.
pub fn render_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(
        DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ) -> std::result::Result<(), String>,
) -> Result<()> {
    register_font();
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        draw(root.clone()).map_err(|e| plot_error(path, e))?;
        root.present().map_err(|e| plot_error(path, e))?;
    }
    let img = RgbImage::from_raw(w, h, buf).ok_or_else(|| plot_error(path, "bad buffer"))?;
    write_png(path, &img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pictures_are_named_by_their_format() {
        assert!(check_extension(Path::new("a/scene.png"), "png").is_ok());
        assert!(check_extension(Path::new("SCENE.PNG"), "png").is_ok());
        for bad in ["scene.jpg", "scene", "scene.png.bak"] {
            let e = check_extension(Path::new(bad), "png")
                .unwrap_err()
                .to_string();
            assert!(e.contains(bad) && e.contains(".png, .gif"), "{e}");
        }
        let img = RgbImage::new(2, 2);
        let dir = tempfile::tempdir().unwrap();
        assert!(write_png(&dir.path().join("x.jpg"), &img).is_err());
        assert!(!dir.path().join("x.jpg").exists());
    }
}
