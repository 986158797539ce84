//! Total-degree multi-index sets (paper footnote 1).

/// All multi-indices `i` in `dims` dimensions with `|i| <= degree`, in graded order: by total
/// degree, then reverse-lexicographic (first component descending), e.g. for `dims = 2`:
/// `[0,0], [1,0], [0,1], [2,0], [1,1], [0,2], ...`.
///
/// The length is `C(dims + degree, dims)`; the first entry is all zeros (for `dims = 0` it is
/// the single empty index).
pub fn total_degree(dims: usize, degree: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::with_capacity(binomial(dims + degree, dims));
    let mut prefix = Vec::with_capacity(dims);
    for t in 0..=degree {
        exactly(dims, t, &mut prefix, &mut out);
    }
    out
}

/// Appends every index of `dims` components summing to `t` after `prefix`, first component
/// descending.
fn exactly(dims: usize, t: usize, prefix: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
    match dims {
        0 if t == 0 => out.push(prefix.clone()),
        0 => {}
        1 => {
            prefix.push(t);
            out.push(prefix.clone());
            prefix.pop();
        }
        _ => {
            for first in (0..=t).rev() {
                prefix.push(first);
                exactly(dims - 1, t - first, prefix, out);
                prefix.pop();
            }
        }
    }
}

/// `C(n, k)` (exact for the sizes used here).
pub fn binomial(n: usize, k: usize) -> usize {
    if k > n {
        return 0;
    }
    let k = k.min(n - k);
    (0..k).fold(1, |acc, i| acc * (n - i) / (i + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_dims_order() {
        let want: Vec<Vec<usize>> = vec![
            vec![0, 0],
            vec![1, 0],
            vec![0, 1],
            vec![2, 0],
            vec![1, 1],
            vec![0, 2],
        ];
        assert_eq!(total_degree(2, 2), want);
    }

    #[test]
    fn counts_and_grading() {
        for dims in 0..5 {
            for degree in 0..7 {
                let set = total_degree(dims, degree);
                // C(n+d, n) by Pascal's rule, independent of `binomial`.
                let mut pascal = vec![vec![1usize; degree + dims + 1]; degree + dims + 1];
                for n in 1..pascal.len() {
                    for k in 1..n {
                        pascal[n][k] = pascal[n - 1][k - 1] + pascal[n - 1][k];
                    }
                }
                assert_eq!(set.len(), pascal[dims + degree][dims]);
                assert_eq!(set.len(), binomial(dims + degree, dims));
                assert!(set[0].iter().all(|i| *i == 0));
                let sums: Vec<usize> = set.iter().map(|i| i.iter().sum()).collect();
                assert!(sums.windows(2).all(|w| w[0] <= w[1]));
                assert!(set.iter().all(|i| i.len() == dims));
                let mut unique = set.clone();
                unique.sort();
                unique.dedup();
                assert_eq!(unique.len(), set.len());
            }
        }
    }
}
