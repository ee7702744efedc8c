// Forward kinematics of a scene's kinematic tree of one-degree-of-freedom joints (revolute
// and prismatic, any axis): the key-point features φ(q), their Jacobian ∂φ/∂q and the task
// frames' positions and Jacobians, with the numerics of src/multiarm_sca/scene/kinematics.py
// (which uses Pinocchio). No allocation after construction.
//
//   oMᵢ = oM_parent(i) · Mᵢ · exp(qᵢ Sᵢ)        (Mᵢ: the joint's placement in its parent)
//   p_f = oM_joint(f) · t_f                      (frames f: key points, then task frames)
//   ∂p_f/∂qⱼ = wⱼ × (p_f − oⱼ) (revolute), wⱼ (prismatic), for the joints j supporting f
//   φ = Rᵦᵀ (p − tᵦ) per key point (the first arm's base frame), ∂φ/∂q = Rᵦᵀ ∂p/∂q
//
// wⱼ is the joint axis in the world, oⱼ the joint origin. The task Jacobians are the
// LOCAL_WORLD_ALIGNED frame Jacobians of Pinocchio: linear rows ∂p/∂q, angular rows wⱼ of the
// revolute supporting joints. Columns are in scene order (`q_index` maps each joint to it).
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "multiarm_sca/model_file.hpp"

namespace multiarm_sca {

/// The kinematic tree of a scene, as extracted from its Pinocchio model (joints in
/// Pinocchio's order: every parent before its children; joint 0 is the world).
struct KinematicTree {
  enum JointKind : int64_t { Revolute = 0, Prismatic = 1 };
  std::vector<int64_t> parent;     ///< (n_joints,) parent joint (0: the world), < own index+1
  std::vector<int64_t> kind;       ///< (n_joints,) JointKind
  std::vector<double> axis;        ///< (n_joints × 3) unit axis in the joint frame
  std::vector<double> placement;   ///< (n_joints × 12) rotation (row-major 3×3), translation
  std::vector<int64_t> q_index;    ///< (n_joints,) index of the joint in the scene's q
  std::vector<int64_t> frame_joint;      ///< (n_frames,) joint each frame is attached to
  std::vector<double> frame_placement;   ///< (n_frames × 12) frame in its joint's frame
  int64_t n_points = 0;                  ///< the first n_points frames are key points
  std::vector<double> base;              ///< (12) the first arm's base frame in the world

  size_t n_joints() const { return parent.size(); }
  size_t n_frames() const { return frame_joint.size(); }
  size_t n_tasks() const { return frame_joint.size() - size_t(n_points); }

  /// Throws std::invalid_argument naming the first inconsistent field.
  void check() const {
    const size_t nj = n_joints(), nf = n_frames();
    auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("kinematic tree: " + what);
    };
    need(kind.size() == nj && q_index.size() == nj, "kind and q_index need one entry per joint");
    need(axis.size() == 3 * nj && placement.size() == 12 * nj,
         "axis needs 3 and placement 12 values per joint");
    need(frame_placement.size() == 12 * nf, "frame_placement needs 12 values per frame");
    need(base.size() == 12, "base needs 12 values");
    need(n_points >= 0 && size_t(n_points) <= nf, "n_points must be within the frames");
    std::vector<bool> seen(nj, false);
    for (size_t j = 0; j < nj; ++j) {
      need(parent[j] >= 0 && size_t(parent[j]) <= j, "a joint's parent must come before it");
      need(kind[j] == Revolute || kind[j] == Prismatic, "joint kind must be 0 or 1");
      need(q_index[j] >= 0 && size_t(q_index[j]) < nj && !seen[size_t(q_index[j])],
           "q_index must be a permutation of the joints");
      seen[size_t(q_index[j])] = true;
      const double* a = &axis[3 * j];
      const double norm2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
      need(std::abs(norm2 - 1.0) < 1e-9, "joint axes must be unit vectors");
    }
    for (size_t f = 0; f < nf; ++f)
      need(frame_joint[f] >= 0 && size_t(frame_joint[f]) <= nj, "frame_joint out of range");
  }
};

/// A placement stored as 12 values (rotation row-major 3 × 3, then translation), the layout of
/// KinematicTree's placements, into R and p.
inline void read_se3(const double* v, Eigen::Matrix3d& R, Eigen::Vector3d& p) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = v[3 * r + c];
  p = Eigen::Vector3d(v[9], v[10], v[11]);
}

/// φ(q), ∂φ/∂q and the task frames of one scene (owns its buffers; not thread-safe).
class SceneKinematics {
 public:
  using Mat3 = Eigen::Matrix3d;
  using Vec3 = Eigen::Vector3d;
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  explicit SceneKinematics(const KinematicTree& t) : tree_(t) {
    tree_.check();
    nj_ = Eigen::Index(t.n_joints());
    nf_ = Eigen::Index(t.n_frames());
    np_ = Eigen::Index(t.n_points);
    R_.resize(size_t(nj_ + 1));
    p_.resize(size_t(nj_ + 1));
    w_.resize(size_t(nj_ + 1));
    M_R_.resize(size_t(nj_));
    M_p_.resize(size_t(nj_));
    F_R_.resize(size_t(nf_));
    F_p_.resize(size_t(nf_));
    for (Eigen::Index j = 0; j < nj_; ++j) read_se3(&t.placement[size_t(12 * j)], M_R_[size_t(j)], M_p_[size_t(j)]);
    for (Eigen::Index f = 0; f < nf_; ++f)
      read_se3(&t.frame_placement[size_t(12 * f)], F_R_[size_t(f)], F_p_[size_t(f)]);
    read_se3(t.base.data(), base_R_, base_t_);
    base_identity_ = base_R_.isIdentity(0.0) && base_t_.isZero(0.0);
    R_[0].setIdentity();
    p_[0].setZero();
    w_[0].setZero();
    points_.resize(nf_, 3);
    phi_.resize(3 * np_);
    jac_ = RowMat::Zero(3 * np_, nj_);
    frame_jac_ = RowMat::Zero(3 * nf_, nj_);
    frame_rot_.resize(size_t(nf_));
  }

  /// The joint-vector rule of the scene (scene/joints.py): q is valid when every
  /// |qⱼ − midⱼ| ≤ halfⱼ (NaN is not); without limits every q is.
  void set_limits(const double* mid, const double* half) {
    mid_.assign(mid, mid + nj_);
    half_.assign(half, half + nj_);
  }
  bool within_limits(const double* q) const {
    if (mid_.empty()) return true;
    bool ok = true;
    for (Eigen::Index j = 0; j < nj_; ++j)
      ok &= std::abs(q[j] - mid_[size_t(j)]) <= half_[size_t(j)];
    return ok;
  }

  Eigen::Index n_q() const { return nj_; }
  Eigen::Index n_features() const { return 3 * np_; }
  Eigen::Index n_tasks() const { return nf_ - np_; }
  const KinematicTree& tree() const { return tree_; }

  /// Forward kinematics at q (n_q, scene order) [rad or m]; with `jacobians` also ∂φ/∂q and
  /// the task Jacobians.
  void update(const double* q, bool jacobians) {
    for (Eigen::Index j = 0; j < nj_; ++j) {
      const size_t js = size_t(j), i = size_t(j + 1), par = size_t(tree_.parent[js]);
      const double qj = q[tree_.q_index[js]];
      const Vec3 a(tree_.axis[3 * js], tree_.axis[3 * js + 1], tree_.axis[3 * js + 2]);
      // oMᵢ = oM_par · M · exp(q S): rotation R_par M_R (rot(a, q)), origin p_par + R_par M_p
      const Mat3 Rpm = R_[par] * M_R_[js];
      p_[i] = p_[par] + R_[par] * M_p_[js];
      if (tree_.kind[js] == KinematicTree::Revolute) {
        R_[i] = Rpm * rotation(a, qj);
      } else {
        R_[i] = Rpm;
        p_[i] += Rpm * (qj * a);
      }
      w_[i] = Rpm * a;  // the axis in the world (rot(a, q) leaves a unchanged)
    }
    for (Eigen::Index f = 0; f < nf_; ++f) {
      const size_t fs = size_t(f), jf = size_t(tree_.frame_joint[fs]);
      points_.row(f) = (p_[jf] + R_[jf] * F_p_[fs]).transpose();
      frame_rot_[fs] = R_[jf] * F_R_[fs];
    }
    for (Eigen::Index k = 0; k < np_; ++k) {
      const Vec3 pk = points_.row(k).transpose();
      phi_.segment<3>(3 * k) = base_identity_ ? pk : Vec3(base_R_.transpose() * (pk - base_t_));
    }
    jacobians_ = jacobians;
    if (!jacobians) return;
    for (Eigen::Index f = 0; f < nf_; ++f) {
      auto rows = frame_jac_.middleRows(3 * f, 3);
      rows.setZero();
      const Vec3 pf = points_.row(f).transpose();
      for (int64_t j = tree_.frame_joint[size_t(f)]; j > 0; j = tree_.parent[size_t(j - 1)]) {
        const size_t js = size_t(j);
        const Eigen::Index col = Eigen::Index(tree_.q_index[js - 1]);
        if (tree_.kind[js - 1] == KinematicTree::Revolute)
          rows.col(col) = w_[js].cross(pf - p_[js]);
        else
          rows.col(col) = w_[js];
      }
    }
    if (base_identity_)
      jac_ = frame_jac_.topRows(3 * np_);
    else
      for (Eigen::Index k = 0; k < np_; ++k)
        jac_.middleRows(3 * k, 3).noalias() =
            base_R_.transpose() * frame_jac_.middleRows(3 * k, 3);
  }

  /// φ (3 n_points) [m], after update().
  const Eigen::VectorXd& features() const { return phi_; }
  /// ∂φ/∂q (3 n_points × n_q, row-major), after update(q, true).
  const RowMat& feature_jacobian() const { return jac_; }
  /// Task-frame origins in the world (n_tasks × 3) [m], after update().
  auto task_positions() const { return points_.bottomRows(nf_ - np_); }
  /// Rotation of frame f (key points, then task frames) in the world, after update().
  const Mat3& frame_rotation(Eigen::Index f) const { return frame_rot_[size_t(f)]; }
  bool has_jacobians() const { return jacobians_; }
  /// World rotation, origin [m] and unit axis of joint i (1..n_q, Pinocchio's order: Data::oMi
  /// and the joint's motion axis; 0: the world), after update().
  const Mat3& joint_rotation(Eigen::Index i) const { return R_[size_t(i)]; }
  const Vec3& joint_origin(Eigen::Index i) const { return p_[size_t(i)]; }
  const Vec3& joint_axis(Eigen::Index i) const { return w_[size_t(i)]; }

  /// Write the stacked task Jacobians, arm by arm 3 (linear, [m/s]) or 6 (with `twist`:
  /// then angular, [rad/s]) rows of n_q columns, world axes, into `out` (row-major, rows
  /// `ld` apart), after update(q, true).
  void task_jacobian_into(double* out, Eigen::Index ld, bool twist) const {
    const int rows = twist ? 6 : 3;
    for (Eigen::Index t = 0; t < nf_ - np_; ++t) {
      const Eigen::Index f = np_ + t;
      for (int r = 0; r < 3; ++r) {
        double* o = out + (t * rows + r) * ld;
        for (Eigen::Index c = 0; c < nj_; ++c) o[c] = frame_jac_(3 * f + r, c);
      }
      if (!twist) continue;
      for (int r = 0; r < 3; ++r) {
        double* o = out + (t * rows + 3 + r) * ld;
        for (Eigen::Index c = 0; c < nj_; ++c) o[c] = 0.0;
      }
      for (int64_t j = tree_.frame_joint[size_t(f)]; j > 0; j = tree_.parent[size_t(j - 1)]) {
        if (tree_.kind[size_t(j - 1)] != KinematicTree::Revolute) continue;
        const Eigen::Index col = Eigen::Index(tree_.q_index[size_t(j - 1)]);
        for (int r = 0; r < 3; ++r) out[(t * rows + 3 + r) * ld + col] = w_[size_t(j)][r];
      }
    }
  }

 private:
  /// Rotation by angle q about the unit axis a (exact for the coordinate axes, as Pinocchio's
  /// JointModelRX/RY/RZ).
  static Mat3 rotation(const Vec3& a, double q) {
    const double s = std::sin(q), c = std::cos(q);
    Mat3 R;
    if (a[0] == 1.0 && a[1] == 0.0 && a[2] == 0.0) {
      R << 1, 0, 0, 0, c, -s, 0, s, c;
    } else if (a[0] == 0.0 && a[1] == 1.0 && a[2] == 0.0) {
      R << c, 0, s, 0, 1, 0, -s, 0, c;
    } else if (a[0] == 0.0 && a[1] == 0.0 && a[2] == 1.0) {
      R << c, -s, 0, s, c, 0, 0, 0, 1;
    } else {  // Rodrigues: c I + s [a]× + (1 − c) a aᵀ
      const double t = 1.0 - c;
      R << c + t * a[0] * a[0], t * a[0] * a[1] - s * a[2], t * a[0] * a[2] + s * a[1],
          t * a[0] * a[1] + s * a[2], c + t * a[1] * a[1], t * a[1] * a[2] - s * a[0],
          t * a[0] * a[2] - s * a[1], t * a[1] * a[2] + s * a[0], c + t * a[2] * a[2];
    }
    return R;
  }

  KinematicTree tree_;
  std::vector<double> mid_, half_;
  Eigen::Index nj_ = 0, nf_ = 0, np_ = 0;
  std::vector<Mat3> R_, M_R_, F_R_, frame_rot_;
  std::vector<Vec3> p_, w_, M_p_, F_p_;
  Mat3 base_R_;
  Vec3 base_t_;
  bool base_identity_ = true, jacobians_ = false;
  Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> points_;
  Eigen::VectorXd phi_;
  RowMat jac_, frame_jac_;
};

/// A scene's kinematic tree and joint limits as written by
/// multiarm_sca.runtime.native_step.save_step_scene (format "multiarm-sca-step-scene", version 1).
struct StepScene {
  KinematicTree tree;
  std::vector<double> lower, upper, velocity;  ///< (n) [rad or m], [rad/s or m/s]
  std::string fingerprint;                     ///< the scene's fingerprint (as in model files)
};

/// Read a step scene file; ModelFormatError naming the problem if it is not one.
inline StepScene read_step_scene(const std::string& path) {
  std::map<std::string, NpyArray> a;
  try {
    a = read_npz(read_file_bytes(path));
  } catch (const std::exception& e) {
    throw ModelFormatError(path, e.what());
  }
  const auto need = [&](const std::string& k) -> const NpyArray& {
    const auto it = a.find(k);
    if (it == a.end()) throw ModelFormatError(path, "missing key " + k);
    return it->second;
  };
  if (need("format").text(0) != "multiarm-sca-step-scene")
    throw ModelFormatError(path, "not a step scene file (format '" + need("format").text(0) + "')");
  if (need("format_version").number(0) != 1.0)
    throw ModelFormatError(path, "step scene format version must be 1");
  const auto reals = [&](const std::string& k) {
    const NpyArray& x = need(k);
    std::vector<double> v(x.size());
    for (size_t i = 0; i < v.size(); ++i) v[i] = x.number(i);
    return v;
  };
  const auto ints = [&](const std::string& k) {
    const auto v = reals(k);
    return std::vector<int64_t>(v.begin(), v.end());
  };
  StepScene s;
  s.tree.parent = ints("parent");
  s.tree.kind = ints("kind");
  s.tree.axis = reals("axis");
  s.tree.placement = reals("placement");
  s.tree.q_index = ints("q_index");
  s.tree.frame_joint = ints("frame_joint");
  s.tree.frame_placement = reals("frame_placement");
  s.tree.n_points = int64_t(need("n_points").number(0));
  s.tree.base = reals("base");
  s.lower = reals("lower");
  s.upper = reals("upper");
  s.velocity = reals("velocity");
  s.fingerprint = need("scene_fingerprint").text(0);
  try {
    s.tree.check();
  } catch (const std::invalid_argument& e) {
    throw ModelFormatError(path, e.what());
  }
  const size_t n = s.tree.n_joints();
  if (s.lower.size() != n || s.upper.size() != n || s.velocity.size() != n)
    throw ModelFormatError(path, "lower, upper and velocity need one entry per joint");
  return s;
}

}  // namespace multiarm_sca
