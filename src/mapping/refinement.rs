//! Map refinement after the traverse (paper §III-D3): per class, DBSCAN over the mapped
//! landmarks' horizontal positions with ε = `epsilon_factor` × the mean nearest-neighbour
//! distance among them; every pair within a cluster gets a zero-displacement factor D_n.

use nalgebra::Vector2;
use ndarray::Array2;
use petal_clustering::{Dbscan, Fit};

/// The clusters of one class: groups of indices into the points given, each of two or more.
#[derive(Clone, Debug, PartialEq)]
pub struct Clustering {
    /// ε_cluster used, m; None when the class had fewer than two landmarks.
    pub epsilon: Option<f64>,
    pub clusters: Vec<Vec<usize>>,
}

/// Mean over the points of the distance to their nearest neighbour; None below two points.
pub fn mean_nearest_neighbour_distance(points: &[Vector2<f64>]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    // O(n²) over at most a few thousand landmarks of a class: well under a second.
    let total: f64 = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            points
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, q)| (p - q).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    Some(total / points.len() as f64)
}

/// DBSCAN (petal-clustering) of one class's horizontal positions. Noise points and clusters of
/// one are left out; clusters come in order of their smallest index, members ascending.
pub fn cluster(points: &[Vector2<f64>], epsilon_factor: f64, min_samples: usize) -> Clustering {
    let Some(mean) = mean_nearest_neighbour_distance(points) else {
        return Clustering {
            epsilon: None,
            clusters: Vec::new(),
        };
    };
    let epsilon = epsilon_factor * mean;
    let data = Array2::from_shape_fn((points.len(), 2), |(i, k)| points[i][k]);
    let mut dbscan = Dbscan {
        eps: epsilon,
        min_samples,
        ..Dbscan::default()
    };
    let (found, _noise) = dbscan.fit(&data, None);
    let mut clusters: Vec<Vec<usize>> = found
        .into_values()
        .filter(|members| members.len() > 1)
        .map(|mut members| {
            members.sort_unstable();
            members
        })
        .collect();
    clusters.sort();
    Clustering {
        epsilon: Some(epsilon),
        clusters,
    }
}

/// Every unordered pair of a cluster's members, the paper's D_n factors.
pub fn pairs(members: &[usize]) -> impl Iterator<Item = (usize, usize)> + '_ {
    members
        .iter()
        .enumerate()
        .flat_map(move |(i, &a)| members[i + 1..].iter().map(move |&b| (a, b)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_of_one_pole_cluster_and_neighbouring_poles_do_not() {
        // Poles at x = 0, 5, 10, 15 m, the one at 5 mapped twice (5 and 5.3). Nearest neighbours
        // by hand: 5, 0.3, 0.3, 4.7, 5 → mean 3.06 m, ε = 1.53 m.
        let points: Vec<Vector2<f64>> = [0.0, 5.0, 5.3, 10.0, 15.0]
            .iter()
            .map(|&x| Vector2::new(x, 0.0))
            .collect();
        assert!((mean_nearest_neighbour_distance(&points).unwrap() - 3.06).abs() < 1e-12);
        let c = cluster(&points, 0.5, 2);
        assert!((c.epsilon.unwrap() - 1.53).abs() < 1e-12);
        assert_eq!(c.clusters, vec![vec![1, 2]]);
        assert_eq!(
            pairs(&[1, 4, 7]).collect::<Vec<_>>(),
            vec![(1, 4), (1, 7), (4, 7)]
        );
        assert_eq!(
            cluster(&points[..1], 0.5, 2),
            Clustering {
                epsilon: None,
                clusters: Vec::new()
            }
        );
    }
}
