//! Deterministic data-parallel helpers: split per-particle arrays and their variable-length
//! (CSR) or fixed-stride rows into disjoint pieces for rayon, without allocating.

/// How the rows of a row slice are laid out.
#[derive(Clone, Copy)]
pub(crate) enum Layout<'a> {
    /// Row i is `off[i]..off[i+1]`.
    Csr(&'a [u32]),
    /// Row i is `i*w..(i+1)*w`.
    Stride(usize),
}

impl Layout<'_> {
    #[inline(always)]
    fn start(&self, i: usize) -> usize {
        match self {
            Layout::Csr(o) => o[i] as usize,
            Layout::Stride(w) => i * w,
        }
    }
}

/// Something that splits like a mutable slice: a slice, or a tuple of slices sharing rows.
pub(crate) trait Rows: Send + Sized {
    /// Split at element `at`.
    fn split_rows(self, at: usize) -> (Self, Self);
}

impl<T: Send> Rows for &mut [T] {
    #[inline(always)]
    fn split_rows(self, at: usize) -> (Self, Self) {
        self.split_at_mut(at)
    }
}

impl<A: Rows, B: Rows> Rows for (A, B) {
    #[inline(always)]
    fn split_rows(self, at: usize) -> (Self, Self) {
        let (a0, a1) = self.0.split_rows(at);
        let (b0, b1) = self.1.split_rows(at);
        ((a0, b0), (a1, b1))
    }
}

#[allow(clippy::too_many_arguments)]
/// Call `f(i, &mut a[i], row_b(i), row_c(i))` for every i in `lo..lo+a.len()`, in parallel.
/// Each call sees only its own rows; the result does not depend on the thread count.
pub(crate) fn for_rows<T, U, V, F>(
    lo: usize,
    a: &mut [T],
    b: U,
    lb: Layout<'_>,
    c: V,
    lc: Layout<'_>,
    grain: usize,
    f: &F,
) where
    T: Send,
    U: Rows,
    V: Rows,
    F: Fn(usize, &mut T, U, V) + Sync,
{
    // per-row results do not depend on where the pieces split: grain-sized chunks serve
    for_chunks(
        lo,
        a,
        b,
        lb,
        c,
        lc,
        grain,
        &|lo, a: &mut [T], mut b: U, mut c: V| {
            for (k, ak) in a.iter_mut().enumerate() {
                let i = lo + k;
                let (br, brest) = b.split_rows(lb.start(i + 1) - lb.start(i));
                let (cr, crest) = c.split_rows(lc.start(i + 1) - lc.start(i));
                b = brest;
                c = crest;
                f(i, ak, br, cr);
            }
        },
    );
}

/// Call `f(start, &mut a[chunk], rows_b(chunk), rows_c(chunk))` for the fixed chunks
/// `[k·chunk, (k+1)·chunk)` of `lo..lo+a.len()` (`lo` a multiple of `chunk`), in parallel. The
/// chunk boundaries depend on `chunk` alone, never on the thread count, so a caller that sums
/// within a chunk in row order gets the same result on any number of threads.
#[allow(clippy::too_many_arguments)]
pub(crate) fn for_chunks<T, U, V, F>(
    lo: usize,
    a: &mut [T],
    b: U,
    lb: Layout<'_>,
    c: V,
    lc: Layout<'_>,
    chunk: usize,
    f: &F,
) where
    T: Send,
    U: Rows,
    V: Rows,
    F: Fn(usize, &mut [T], U, V) + Sync,
{
    let chunk = chunk.max(1);
    let chunks = a.len().div_ceil(chunk);
    if chunks <= 1 {
        f(lo, a, b, c);
        return;
    }
    let mid = (chunks / 2) * chunk;
    let (a0, a1) = a.split_at_mut(mid);
    let (b0, b1) = b.split_rows(lb.start(lo + mid) - lb.start(lo));
    let (c0, c1) = c.split_rows(lc.start(lo + mid) - lc.start(lo));
    rayon::join(
        || for_chunks(lo, a0, b0, lb, c0, lc, chunk, f),
        || for_chunks(lo + mid, a1, b1, lb, c1, lc, chunk, f),
    );
}
