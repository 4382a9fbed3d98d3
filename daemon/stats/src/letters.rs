//! Compact letter display: groups that share a letter do not differ significantly.
//!
//! The insert-and-absorb algorithm (Piepho 2004, *J. Comput. Graph. Stat.* 13:456): start with
//! one letter column holding every group; for each significant pair (i, j), every column that
//! holds both is split into a copy without i and a copy without j; then any column contained in
//! another is absorbed (removed). The result has, for every pair, a shared letter exactly when the
//! pair is not significant. Columns are lettered `a`, `b`, … in order of the highest-mean group
//! they contain, so the group with the largest mean carries `a`.

use std::collections::BTreeSet;

/// Letters for `means.len()` groups; `significant(i, j)` (i < j) says whether groups i and j
/// differ. Returns one string per group, in input order.
pub fn compact_letters(means: &[f64], significant: impl Fn(usize, usize) -> bool) -> Vec<String> {
    let k = means.len();
    if k == 0 {
        return Vec::new();
    }
    let mut columns: Vec<BTreeSet<usize>> = vec![(0..k).collect()];
    for i in 0..k {
        for j in i + 1..k {
            if !significant(i, j) {
                continue;
            }
            let mut next: Vec<BTreeSet<usize>> = Vec::with_capacity(columns.len() + 1);
            for col in columns.drain(..) {
                if col.contains(&i) && col.contains(&j) {
                    let mut without_i = col.clone();
                    without_i.remove(&i);
                    let mut without_j = col;
                    without_j.remove(&j);
                    next.push(without_i);
                    next.push(without_j);
                } else {
                    next.push(col);
                }
            }
            columns = absorb(next);
        }
    }
    // Order the columns by their best-ranked member (descending mean, ties by input order).
    let mut rank: Vec<usize> = (0..k).collect();
    rank.sort_by(|&x, &y| means[y].total_cmp(&means[x]).then(x.cmp(&y)));
    let mut position = vec![0; k];
    for (r, &g) in rank.iter().enumerate() {
        position[g] = r;
    }
    columns.sort_by_key(|col| {
        let mut ranks: Vec<usize> = col.iter().map(|&g| position[g]).collect();
        ranks.sort_unstable();
        ranks
    });
    let mut out = vec![String::new(); k];
    for (c, col) in columns.iter().enumerate() {
        let label = letter(c);
        for &g in col {
            out[g].push_str(&label);
        }
    }
    out
}

/// Remove empty columns, duplicates and columns contained in another.
fn absorb(columns: Vec<BTreeSet<usize>>) -> Vec<BTreeSet<usize>> {
    let mut kept: Vec<BTreeSet<usize>> = Vec::with_capacity(columns.len());
    for (idx, col) in columns.iter().enumerate() {
        if col.is_empty() {
            continue;
        }
        let absorbed = columns.iter().enumerate().any(|(other_idx, other)| {
            other_idx != idx && col.is_subset(other) && (col.len() < other.len() || other_idx < idx)
        });
        if !absorbed {
            kept.push(col.clone());
        }
    }
    kept
}

/// `a`…`z`, then `A`…`Z`, then `{53}`, `{54}`, … (never ambiguous when concatenated).
fn letter(index: usize) -> String {
    const LOWER: &[u8; 26] = b"abcdefghijklmnopqrstuvwxyz";
    const UPPER: &[u8; 26] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZ";
    match index {
        0..=25 => (LOWER[index] as char).to_string(),
        26..=51 => (UPPER[index - 26] as char).to_string(),
        _ => format!("{{{}}}", index + 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shares(a: &str, b: &str) -> bool {
        a.chars().any(|c| b.contains(c))
    }

    #[test]
    fn all_different() {
        let l = compact_letters(&[3.0, 1.0, 2.0], |_, _| true);
        assert_eq!(l, vec!["a", "c", "b"]);
    }

    #[test]
    fn none_different() {
        let l = compact_letters(&[3.0, 1.0, 2.0], |_, _| false);
        assert_eq!(l, vec!["a", "a", "a"]);
    }

    #[test]
    fn overlapping_groups() {
        // Means 5 > 4 > 3 > 2; only (0, 3) and (1, 3) differ... and (0, 2).
        let sig = |i: usize, j: usize| matches!((i, j), (0, 3) | (1, 3) | (0, 2));
        let l = compact_letters(&[5.0, 4.0, 3.0, 2.0], sig);
        for i in 0..4 {
            for j in i + 1..4 {
                assert_eq!(shares(&l[i], &l[j]), !sig(i, j), "{i} {j}: {l:?}");
            }
        }
        assert_eq!(l[0], "a");
    }

    #[test]
    fn many_columns_stay_unambiguous() {
        assert_eq!(letter(0), "a");
        assert_eq!(letter(26), "A");
        assert_eq!(letter(52), "{53}");
    }
}
