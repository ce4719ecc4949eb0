//! Text on figures: lines measured, wrapped and rasterized with the shipped DejaVu Sans
//! through `ab_glyph` (kerning and side bearings included), blended onto RGB images.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use image::RgbImage;

use crate::plot::FONT_BYTES;

/// The shipped font, parsed once. `None` only if the bundled file were corrupt (then
/// figures are drawn without text rather than failing).
fn font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
}

/// Height of one line of text at `px` (ascent − descent + line gap), pixels.
pub(crate) fn line_height(px: f32) -> f32 {
    match font() {
        Some(f) => {
            let s = f.as_scaled(PxScale::from(px));
            (s.ascent() - s.descent() + s.line_gap()).ceil()
        }
        None => px * 1.2,
    }
}

/// Advance width of `text` at `px`, pixels (kerning included).
pub(crate) fn text_width(text: &str, px: f32) -> f32 {
    let Some(f) = font() else {
        return 0.0;
    };
    let s = f.as_scaled(PxScale::from(px));
    let mut w = 0.0;
    let mut prev = None;
    for c in text.chars() {
        let id = s.glyph_id(c);
        if let Some(p) = prev {
            w += s.kern(p, id);
        }
        w += s.h_advance(id);
        prev = Some(id);
    }
    w
}

/// The longest prefix of `word` (at least one character) that fits `max_w`, and the rest.
fn split_word(word: &str, px: f32, max_w: f32) -> (&str, &str) {
    let mut end = word.chars().next().map_or(0, char::len_utf8);
    for (i, c) in word.char_indices().skip(1) {
        if text_width(&word[..i + c.len_utf8()], px) > max_w {
            break;
        }
        end = i + c.len_utf8();
    }
    word.split_at(end)
}

/// `text` broken into lines no wider than `max_w` at `px`: at spaces where possible,
/// inside a word only when the word alone is wider than a line. Runs of spaces count as
/// one; an empty text gives no lines.
pub(crate) fn wrap(text: &str, px: f32, max_w: f32) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate, px) <= max_w {
            line = candidate;
            continue;
        }
        if !line.is_empty() {
            lines.push(std::mem::take(&mut line));
        }
        let mut rest = word;
        while text_width(rest, px) > max_w {
            let (head, tail) = split_word(rest, px, max_w);
            lines.push(head.to_string());
            rest = tail;
        }
        line = rest.to_string();
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// [`wrap`] limited to `max_lines` lines; a cut last line ends in "…".
pub(crate) fn wrap_lines(text: &str, px: f32, max_w: f32, max_lines: usize) -> Vec<String> {
    let mut lines = wrap(text, px, max_w);
    if lines.len() > max_lines && max_lines > 0 {
        lines.truncate(max_lines);
        let last = lines.last_mut().expect("max_lines > 0");
        while !last.is_empty() && text_width(&format!("{last}…"), px) > max_w {
            last.pop();
        }
        last.push('…');
    }
    lines
}

/// Draws one line of `text` at `px` with its top-left corner at `(x, y)`, antialiased
/// (coverage-blended into the pixels under it); what falls outside `img` is clipped.
pub(crate) fn draw_text(img: &mut RgbImage, text: &str, (x, y): (f32, f32), px: f32, rgb: [u8; 3]) {
    let Some(f) = font() else {
        return;
    };
    let scale = PxScale::from(px);
    let s = f.as_scaled(scale);
    let baseline = y + s.ascent();
    let (w, h) = (img.width() as i32, img.height() as i32);
    let mut caret = x;
    let mut prev = None;
    for c in text.chars() {
        let id = s.glyph_id(c);
        if let Some(p) = prev {
            caret += s.kern(p, id);
        }
        prev = Some(id);
        let glyph = id.with_scale_and_position(scale, point(caret, baseline));
        caret += s.h_advance(id);
        let Some(outline) = f.outline_glyph(glyph) else {
            continue;
        };
        let b = outline.px_bounds();
        outline.draw(|gx, gy, cov| {
            let (px_x, px_y) = (b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
            if px_x < 0 || px_y < 0 || px_x >= w || px_y >= h {
                return;
            }
            let a = cov.clamp(0.0, 1.0);
            let p = img.get_pixel_mut(px_x as u32, px_y as u32);
            for (dst, src) in p.0.iter_mut().zip(rgb) {
                *dst = (*dst as f32 * (1.0 - a) + src as f32 * a).round() as u8;
            }
        });
    }
}

/// Fills the rectangle `[x0, x1) × [y0, y1)` (clipped) with `rgb` at opacity `alpha`.
pub(crate) fn fill_rect(
    img: &mut RgbImage,
    (x0, y0): (i32, i32),
    (x1, y1): (i32, i32),
    rgb: [u8; 3],
    alpha: f32,
) {
    let (w, h) = (img.width() as i32, img.height() as i32);
    for y in y0.max(0)..y1.min(h) {
        for x in x0.max(0)..x1.min(w) {
            let p = img.get_pixel_mut(x as u32, y as u32);
            for (dst, src) in p.0.iter_mut().zip(rgb) {
                *dst = (*dst as f32 * (1.0 - alpha) + src as f32 * alpha).round() as u8;
            }
        }
    }
}

/// `img` on a white canvas at least `min_width` wide, with `caption` below it: each entry
/// a paragraph wrapped to the canvas width at `px` (at most `max_lines` lines each), 6 px
/// margins.
pub(crate) fn with_caption(
    img: &RgbImage,
    caption: &[String],
    px: f32,
    min_width: u32,
    max_lines: usize,
) -> RgbImage {
    let width = img.width().max(min_width);
    let margin = 6.0;
    let lines: Vec<String> = caption
        .iter()
        .flat_map(|c| wrap_lines(c, px, width as f32 - 2.0 * margin, max_lines))
        .collect();
    let lh = line_height(px);
    let text_h = if lines.is_empty() {
        0
    } else {
        (lh * lines.len() as f32 + 2.0 * margin).ceil() as u32
    };
    let mut out = RgbImage::from_pixel(width, img.height() + text_h, image::Rgb([255; 3]));
    image::imageops::replace(&mut out, img, 0, 0);
    for (k, line) in lines.iter().enumerate() {
        let y = img.height() as f32 + margin + lh * k as f32;
        draw_text(&mut out, line, (margin, y), px, [0, 0, 0]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_space_is_wider_than_nothing() {
        assert!(text_width("cube in", 14.0) > text_width("cubein", 14.0) + 3.0);
        assert!(text_width("", 14.0) == 0.0);
        assert!(line_height(14.0) >= 14.0);
    }

    #[test]
    fn wrapped_lines_fit_and_keep_every_word() {
        let text = "heldout_words #3: the brick goes into the quadrilateral reddish dish please";
        let squeezed = |s: &str| s.replace(' ', "");
        for max_w in [60.0, 120.0, 300.0] {
            let lines = wrap(text, 12.0, max_w);
            assert!(
                lines.iter().all(|l| text_width(l, 12.0) <= max_w),
                "{lines:?}"
            );
            assert_eq!(squeezed(&lines.concat()), squeezed(text), "{max_w}");
            // Where every word fits a line, lines break only at spaces.
            if max_w >= 120.0 {
                assert_eq!(lines.join(" "), text, "{max_w}");
            }
        }
        assert_eq!(wrap("a  b", 12.0, 500.0), vec!["a b"]);
        assert!(wrap("   ", 12.0, 50.0).is_empty());
        // A word wider than the line is split, not lost.
        let lines = wrap("quadrilateralquadrilateral", 12.0, 40.0);
        assert!(lines.len() > 1);
        assert_eq!(lines.concat(), "quadrilateralquadrilateral");
        assert!(lines.iter().all(|l| text_width(l, 12.0) <= 40.0));
    }

    #[test]
    fn cut_paragraphs_end_in_an_ellipsis() {
        let lines = wrap_lines(&"word ".repeat(40), 12.0, 80.0, 2);
        assert_eq!(lines.len(), 2);
        assert!(lines[1].ends_with('…'));
        assert!(text_width(&lines[1], 12.0) <= 80.0);
    }

    #[test]
    fn text_is_drawn_inside_its_box_only() {
        let mut img = RgbImage::from_pixel(200, 40, image::Rgb([255; 3]));
        draw_text(&mut img, "cube in the bowl", (10.0, 10.0), 14.0, [0, 0, 0]);
        let dark: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] < 128)
            .map(|(x, y, _)| (x, y))
            .collect();
        assert!(dark.len() > 50);
        let w = text_width("cube in the bowl", 14.0);
        assert!(dark.iter().all(|&(x, y)| x >= 10
            && (x as f32) <= 10.0 + w + 1.0
            && (10..=10 + line_height(14.0) as u32).contains(&y)));
        // The gap between "cube" and "in" is a column without ink.
        let gap_from = 10.0 + text_width("cube", 14.0);
        let gap_to = 10.0 + text_width("cube ", 14.0);
        let inked = |x: u32| dark.iter().any(|&(dx, _)| dx == x);
        assert!((gap_from.ceil() as u32..gap_to.floor() as u32).any(|x| !inked(x)));
    }
}
