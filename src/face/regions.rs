//! Binary masks on a pixel grid: connected components and hole filling.

/// A binary mask, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// One flag per pixel.
    pub bits: Vec<bool>,
}

/// A connected component: its pixels (linear indices) and bounding box.
#[derive(Debug, Clone)]
pub struct Component {
    /// Linear pixel indices.
    pub pixels: Vec<usize>,
    /// Leftmost column.
    pub x0: usize,
    /// Rightmost column (inclusive).
    pub x1: usize,
    /// Top row.
    pub y0: usize,
    /// Bottom row (inclusive).
    pub y1: usize,
    /// Centroid (pixel centres at `i + 0.5`).
    pub centroid: [f32; 2],
}

impl Component {
    /// Width of the bounding box.
    pub fn w(&self) -> usize {
        self.x1 - self.x0 + 1
    }

    /// Height of the bounding box.
    pub fn h(&self) -> usize {
        self.y1 - self.y0 + 1
    }
}

impl Mask {
    /// An all-false mask.
    pub fn new(width: usize, height: usize) -> Self {
        Mask {
            width,
            height,
            bits: vec![false; width * height],
        }
    }

    /// A mask from a predicate on linear indices.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(usize) -> bool) -> Self {
        Mask {
            width,
            height,
            bits: (0..width * height).map(f).collect(),
        }
    }

    /// The mask of a component's pixels.
    pub fn of(width: usize, height: usize, pixels: &[usize]) -> Self {
        let mut m = Mask::new(width, height);
        for &p in pixels {
            m.bits[p] = true;
        }
        m
    }

    /// Set pixels.
    pub fn count(&self) -> usize {
        self.bits.iter().filter(|b| **b).count()
    }

    /// The flag at `(x, y)`, false outside the grid.
    pub fn at(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.bits[y as usize * self.width + x as usize]
    }

    /// Connected components of the set pixels (8-connected if `diag`, else 4-connected), largest first.
    pub fn components(&self, diag: bool) -> Vec<Component> {
        let (w, h) = (self.width, self.height);
        let mut seen = vec![false; w * h];
        let mut out = Vec::new();
        let mut stack = Vec::new();
        for start in 0..w * h {
            if !self.bits[start] || seen[start] {
                continue;
            }
            seen[start] = true;
            stack.push(start);
            let mut pixels = Vec::new();
            while let Some(p) = stack.pop() {
                pixels.push(p);
                let (x, y) = ((p % w) as i64, (p / w) as i64);
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        if (dx == 0 && dy == 0) || (!diag && dx != 0 && dy != 0) {
                            continue;
                        }
                        let (nx, ny) = (x + dx, y + dy);
                        if self.at(nx, ny) {
                            let q = ny as usize * w + nx as usize;
                            if !seen[q] {
                                seen[q] = true;
                                stack.push(q);
                            }
                        }
                    }
                }
            }
            out.push(component(w, pixels));
        }
        out.sort_by_key(|c| std::cmp::Reverse(c.pixels.len()));
        out
    }

    /// The mask with its holes filled: every unset pixel that no 4-connected path of unset pixels joins
    /// to the grid border becomes set.
    pub fn filled(&self) -> Mask {
        let (w, h) = (self.width, self.height);
        let mut outside = vec![false; w * h];
        let mut stack = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if (x == 0 || y == 0 || x == w - 1 || y == h - 1) && !self.bits[y * w + x] {
                    outside[y * w + x] = true;
                    stack.push(y * w + x);
                }
            }
        }
        while let Some(p) = stack.pop() {
            let (x, y) = ((p % w) as i64, (p / w) as i64);
            for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                    let q = ny as usize * w + nx as usize;
                    if !self.bits[q] && !outside[q] {
                        outside[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
        Mask {
            width: w,
            height: h,
            bits: outside.iter().map(|o| !o).collect(),
        }
    }
}

fn component(w: usize, pixels: Vec<usize>) -> Component {
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    let (mut sx, mut sy) = (0.0f64, 0.0f64);
    for &p in &pixels {
        let (x, y) = (p % w, p / w);
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
        sx += x as f64 + 0.5;
        sy += y as f64 + 0.5;
    }
    let n = pixels.len() as f64;
    Component {
        centroid: [(sx / n) as f32, (sy / n) as f32],
        pixels,
        x0,
        x1,
        y0,
        y1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_and_holes() {
        // A 5x5 ring with a hole in the middle, and a separate pixel in the corner.
        let mut m = Mask::new(7, 7);
        for y in 1..6 {
            for x in 1..6 {
                if x == 1 || x == 5 || y == 1 || y == 5 {
                    m.bits[y * 7 + x] = true;
                }
            }
        }
        m.bits[0] = false;
        m.bits[6 * 7 + 6] = true;
        // The corner pixel touches the ring only diagonally.
        assert_eq!(m.components(true).len(), 1);
        let c = m.components(false);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].pixels.len(), 16);
        assert_eq!((c[0].x0, c[0].x1, c[0].y0, c[0].y1), (1, 5, 1, 5));
        assert_eq!(c[0].centroid, [3.5, 3.5]);
        let f = m.filled();
        assert_eq!(f.count(), 25 + 1);
        assert!(f.at(3, 3) && !f.at(0, 0));
    }
}
