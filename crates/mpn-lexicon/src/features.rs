//! The grounded feature vector of a word and the colour maths behind it.

use palette::color_difference::Ciede2000;
use palette::{IntoColor, Lab, Srgb};
use serde::{Deserialize, Serialize};

use crate::lexicon::{GroundedEntry, ShapeClass};

/// How a colour word's features are measured (`"full"` or `"chromatic"` in a config).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ColourMetric {
    /// `L/100` and ΔE₀₀ in full: lightness counts like hue and chroma (the first grounded
    /// vectors; checkpoints trained with them keep reading them).
    #[default]
    Full,
    /// Hue and chroma only: the feature is `C*/100` instead of `L/100`, and ΔE₀₀ is taken
    /// at equal lightness. A colour name names a hue; lightness is what "dark" and "light"
    /// change (a dark blue is still blue), and the bowls' colours differ by hue. With
    /// lightness counted, a dark pink such as XKCD's *magenta* sits as near the red bowl
    /// as the pink one.
    Chromatic,
}

/// How the grounded part of a word vector is built (see the crate docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Grounding {
    /// Colours the similarities `s_i` are measured to, sRGB.
    pub anchors: Vec<[u8; 3]>,
    /// Multiplies the grounded part (GloVe vectors have norm ≈ 5; the features ≈ 1).
    pub scale: f32,
    /// Whether lightness counts.
    pub metric: ColourMetric,
}

/// Grounded features per entry: 7 + number of anchors.
pub fn grounded_dim(anchors: usize) -> usize {
    7 + anchors
}

/// CIELAB (D65) of an sRGB colour.
pub fn srgb_to_lab(rgb: [u8; 3]) -> [f32; 3] {
    let lab: Lab = Srgb::new(rgb[0], rgb[1], rgb[2])
        .into_format::<f32>()
        .into_linear()
        .into_color();
    [lab.l, lab.a, lab.b]
}

/// CIELAB chroma `C* = √(a*² + b*²)`: how far a colour is from grey.
pub fn chroma(lab: [f32; 3]) -> f32 {
    lab[1].hypot(lab[2])
}

/// CIEDE2000 colour difference of two CIELAB colours.
pub fn delta_e2000(a: [f32; 3], b: [f32; 3]) -> f32 {
    let lab = |c: [f32; 3]| Lab::<palette::white_point::D65, f32>::new(c[0], c[1], c[2]);
    lab(a).difference(lab(b))
}

impl ColourMetric {
    /// ΔE₀₀ of two CIELAB colours under this metric: at equal lightness for
    /// [`ColourMetric::Chromatic`].
    pub fn delta_e(self, a: [f32; 3], b: [f32; 3]) -> f32 {
        match self {
            ColourMetric::Full => delta_e2000(a, b),
            ColourMetric::Chromatic => delta_e2000([50.0, a[1], a[2]], [50.0, b[1], b[2]]),
        }
    }
}

impl Grounding {
    /// The grounded part `scale · g` of a word's vector (zeros for `None`).
    pub fn features(&self, entry: Option<&GroundedEntry>) -> Vec<f32> {
        let mut g = vec![0f32; grounded_dim(self.anchors.len())];
        let Some(e) = entry else {
            return g;
        };
        if let Some(lab) = e.lab {
            g[0] = 1.0;
            g[1] = match self.metric {
                ColourMetric::Full => lab[0] / 100.0,
                ColourMetric::Chromatic => chroma(lab) / 100.0,
            };
            g[2] = lab[1] / 100.0;
            g[3] = lab[2] / 100.0;
            for (i, a) in self.anchors.iter().enumerate() {
                let de = self.metric.delta_e(lab, srgb_to_lab(*a)) / 25.0;
                g[7 + i] = (-0.5 * de * de).exp();
            }
        }
        g[4] = e.size.unwrap_or(0.0);
        g[5] = (e.shape == Some(ShapeClass::Round)) as u8 as f32;
        g[6] = (e.shape == Some(ShapeClass::Square)) as u8 as f32;
        for v in &mut g {
            *v *= self.scale;
        }
        g
    }
}
