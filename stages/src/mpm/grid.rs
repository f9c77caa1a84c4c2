//! The background grid: nodes stored in 4x4x4 blocks so a particle's 3x3x3 stencil touches at
//! most 8 blocks, and so that only blocks near particles are cleared and updated.
//!
//! Blocks are also the unit of parallel scatter. A particle whose stencil starts in block B
//! writes only to B and its +1 neighbours on each axis, so blocks whose coordinates have the
//! same parities (one of 8 "colours") never write to the same node. Scattering colour by colour,
//! each block by one thread and its particles in a fixed order, adds every node's
//! contributions in the same order whatever the thread count: no atomics, identical bytes.

use super::Real;

pub(crate) const BLOCK: usize = 4;
const BLOCK_NODES: usize = BLOCK * BLOCK * BLOCK;

/// Momentum (x, y, z) and mass during transfer; velocity (x, y, z) and mass after the update.
pub(crate) type Node = [Real; 4];

#[derive(Clone)]
/// The background grid of the MLS-MPM simulation, stored in blocks.
pub struct Grid {
    /// Nodes per axis (a multiple of BLOCK).
    pub n: usize,
    /// Cell size.
    pub dx: Real,
    pub(crate) inv_dx: Real,
    /// Blocks per axis.
    pub nb: usize,
    /// Nodes, block by block.
    pub nodes: Vec<Node>,
    /// Blocks holding data this step, ascending.
    pub(crate) active: Vec<u32>,
    marks: Vec<bool>,
}

impl Grid {
    /// An `n`^3 grid over the unit cube (`n` a multiple of the block size).
    pub fn new(n: usize) -> Grid {
        assert!(n.is_multiple_of(BLOCK) && n >= 2 * BLOCK, "grid resolution must be a multiple of {BLOCK}");
        let nb = n / BLOCK;
        Grid {
            n,
            dx: 1.0 / n as Real,
            inv_dx: n as Real,
            nb,
            nodes: vec![[0.0; 4]; nb * nb * nb * BLOCK_NODES],
            active: Vec::new(),
            marks: vec![false; nb * nb * nb],
        }
    }

    #[inline(always)]
    /// Index of node (`i`, `j`, `k`).
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        let b = ((i / BLOCK) * self.nb + j / BLOCK) * self.nb + k / BLOCK;
        b * BLOCK_NODES + ((i % BLOCK) * BLOCK + j % BLOCK) * BLOCK + k % BLOCK
    }

    /// The node index is separable: index(i, j, k) = x[i] + y[j] + z[k] for the three nodes a
    /// stencil starting at `base` covers on each axis. Stencil loops add three numbers per node
    /// instead of recomputing block and local coordinates.
    #[inline(always)]
    pub(crate) fn stencil_offsets(&self, base: [usize; 3]) -> [[usize; 3]; 3] {
        let strides = [self.nb * self.nb * BLOCK_NODES, self.nb * BLOCK_NODES, BLOCK_NODES];
        let local = [BLOCK * BLOCK, BLOCK, 1];
        let mut out = [[0; 3]; 3];
        for a in 0..3 {
            for o in 0..3 {
                let c = base[a] + o;
                out[a][o] = (c / BLOCK) * strides[a] + (c % BLOCK) * local[a];
            }
        }
        out
    }

    pub(crate) fn block_of(&self, base: [usize; 3]) -> usize {
        ((base[0] / BLOCK) * self.nb + base[1] / BLOCK) * self.nb + base[2] / BLOCK
    }

    pub(crate) fn block_coords(&self, b: usize) -> [usize; 3] {
        [b / (self.nb * self.nb), (b / self.nb) % self.nb, b % self.nb]
    }

    /// Scatter colour of a block: the parities of its coordinates.
    pub fn colour(&self, b: usize) -> usize {
        let [i, j, k] = self.block_coords(b);
        (i & 1) << 2 | (j & 1) << 1 | (k & 1)
    }

    /// Marks the blocks a stencil starting in block `b` can touch.
    pub(crate) fn mark_stencil(&mut self, b: usize) {
        let [i, j, k] = self.block_coords(b);
        for di in 0..2 {
            for dj in 0..2 {
                for dk in 0..2 {
                    let (a, c, e) = (i + di, j + dj, k + dk);
                    if a < self.nb && c < self.nb && e < self.nb {
                        self.marks[(a * self.nb + c) * self.nb + e] = true;
                    }
                }
            }
        }
    }

    /// Turns the marks into the sorted active list and zeroes those blocks.
    pub(crate) fn activate_marked(&mut self) {
        self.active.clear();
        for (b, m) in self.marks.iter_mut().enumerate() {
            if *m {
                self.active.push(b as u32);
                *m = false;
            }
        }
        for &b in &self.active {
            let s = b as usize * BLOCK_NODES;
            self.nodes[s..s + BLOCK_NODES].fill([0.0; 4]);
        }
    }

    /// The world position of node (i, j, k) of block `b`'s local node `l`.
    pub(crate) fn node_coords(&self, b: usize, l: usize) -> [usize; 3] {
        let [bi, bj, bk] = self.block_coords(b);
        [bi * BLOCK + l / (BLOCK * BLOCK), bj * BLOCK + (l / BLOCK) % BLOCK, bk * BLOCK + l % BLOCK]
    }

    pub(crate) const BLOCK_NODES: usize = BLOCK_NODES;
}

/// Quadratic B-spline weights and the stencil's first node for one coordinate (in cells).
/// Coordinates are positive (particles stay inside the walls), so truncation is the floor; it
/// avoids a libm call on CPUs without SSE4.1 rounding.
#[inline(always)]
pub(crate) fn stencil(x_cells: Real) -> (usize, Real, [Real; 3]) {
    debug_assert!(x_cells >= 0.5);
    let base = (x_cells - 0.5) as usize;
    let fx = x_cells - base as Real;
    let w = [0.5 * (1.5 - fx) * (1.5 - fx), 0.75 - (fx - 1.0) * (fx - 1.0), 0.5 * (fx - 0.5) * (fx - 0.5)];
    (base, fx, w)
}
