// The exact near field inside the compiled control step: from the step's own forward kinematics
// (kinematics.hpp) the hull placements oMg = oMi · iMg and the world joint Jacobians in the
// layout of Pinocchio's Data::J, then NearFieldEvaluator::evaluate (broad phase, cached bound,
// coal distances, gradient rows) and the clearance rows (nearfield.hpp clearance_rows) into the
// step's QP, all within ControlStep::evaluate (set_extra_rows). No Pinocchio call.
//
// Data::J after computeJointJacobians holds, per joint j (one column, Pinocchio's velocity
// order), the spatial motion of the joint in the world frame at the world origin:
//   revolute:  linear = oⱼ × wⱼ, angular = wⱼ;    prismatic: linear = wⱼ, angular = 0
// (wⱼ the world axis, oⱼ the joint origin), so that a point p of a body moving with joint j
// has the velocity linear + angular × p per unit q̇ⱼ.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "multiarm_sca/kinematics.hpp"
#include "multiarm_sca/nearfield.hpp"
#include "multiarm_sca/step.hpp"

namespace multiarm_sca {

/// The near-field rows of one control step (the evaluator and the output buffers are owned by
/// the caller and must outlive it).
class NearFieldRows {
 public:
  /// hull_joint (n_hulls): the Pinocchio joint of each hull (0: the world); hull_placement
  /// (n_hulls × 12): each hull in its joint's frame (rotation row-major, then translation);
  /// out: the evaluator's output buffers; placements (n_hulls × 12, or null): where the hull
  /// placements are written (rotation column-major, then translation, as Pinocchio's oMg);
  /// pair_margin: the margin [m] of each arm pair; k, push: the barrier gain [1/s] and push
  /// fraction; row: the first QP inequality row of the near field (max_rows rows).
  NearFieldRows(NearFieldEvaluator& ev, const SceneKinematics& kin,
                const std::vector<int64_t>& hull_joint, const std::vector<double>& hull_placement,
                const NearFieldOutput& out, double* placements,
                const std::vector<double>& pair_margin, double k, double push, Eigen::Index row,
                Eigen::Index n_inequalities)
      : ev_(ev),
        out_(out),
        placements_(placements),
        hull_joint_(hull_joint),
        pair_margin_(pair_margin),
        k_(k),
        push_(push),
        row_(row) {
    const auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("near field in the step: " + what);
    };
    const size_t n = ev.n_hulls();
    need(hull_joint.size() == n && hull_placement.size() == 12 * n,
         "one joint and 12 placement values per hull are needed");
    need(ev.nv() == int(kin.n_q()) && ev.n_active() == int(kin.n_q()),
         "the near field and the kinematics have different joint counts");
    for (int64_t j : hull_joint)
      need(j >= 0 && j <= int64_t(kin.n_q()), "a hull's joint is outside the kinematic tree");
    need(row >= 0 && row + ev.max_rows() <= n_inequalities,
         "the near-field rows do not fit in the QP's inequality rows");
    need(k > 0 && push > 0 && push <= 1, "barrier settings out of range");
    for (double m : pair_margin) need(std::isfinite(m), "margins must be finite");
    R_.resize(n);
    t_.resize(n);
    for (size_t h = 0; h < n; ++h) read_se3(&hull_placement[12 * h], R_[h], t_[h]);
    if (!placements_) {
      own_.assign(12 * n, 0.0);
      placements_ = own_.data();
    }
    J_.assign(size_t(6 * kin.n_q()), 0.0);
    margin_.assign(size_t(ev.max_rows()), 0.0);
  }

  /// The near field at the kinematics' last update (with Jacobians) and its rows into C (row
  /// stride ldC) and u, with the velocity box lo/hi [rad/s]. Returns whether they are finite
  /// (false, too, for a row whose arm pair has no margin).
  /// With `accel` (n joint acceleration limits, or null) the rows' bounds are braked (β =
  /// brake, see clearance_rows).
  bool operator()(const SceneKinematics& kin, const double* lo, const double* hi, double* C,
                  int64_t ldC, double* u, const double* accel = nullptr, double brake = 0.0,
                  const double* outer_lo = nullptr, const double* outer_hi = nullptr) {
    const size_t n = hull_joint_.size();
    for (size_t h = 0; h < n; ++h) {  // oMg = oMi · iMg
      const Eigen::Index j = Eigen::Index(hull_joint_[h]);
      const auto& Ri = kin.joint_rotation(j);
      const Eigen::Matrix3d R = Ri * R_[h];
      const Eigen::Vector3d t = kin.joint_origin(j) + Ri * t_[h];
      double* P = placements_ + 12 * h;
      for (int c = 0; c < 3; ++c)
        for (int r = 0; r < 3; ++r) P[3 * c + r] = R(r, c);
      for (int r = 0; r < 3; ++r) P[9 + r] = t[r];
    }
    const Eigen::Index nv = kin.n_q();
    const auto& kind = kin.tree().kind;
    for (Eigen::Index j = 0; j < nv; ++j) {  // Data::J, column j = joint j + 1
      const Eigen::Vector3d& w = kin.joint_axis(j + 1);
      Eigen::Vector3d lin, ang;
      if (kind[size_t(j)] == KinematicTree::Revolute) {
        lin = kin.joint_origin(j + 1).cross(w);
        ang = w;
      } else {
        lin = w;
        ang.setZero();
      }
      for (int r = 0; r < 3; ++r) {
        J_[size_t(r * nv + j)] = lin[r];
        J_[size_t((3 + r) * nv + j)] = ang[r];
      }
    }
    counts_ = ev_.evaluate(StridedView{placements_, 12, 1}, StridedView{J_.data(), int64_t(nv), 1},
                           out_);
    bool ok = true;
    for (int r = 0; r < counts_.count; ++r) {
      const int64_t a = out_.arm_pair[r];
      if (a < 0 || size_t(a) >= pair_margin_.size()) {
        ok = false;
        margin_[size_t(r)] = 0.0;
      } else {
        margin_[size_t(r)] = pair_margin_[size_t(a)];
      }
    }
    const double* value = out_.value ? out_.value : ev_.values();
    const bool finite = clearance_rows(counts_.count, ev_.max_rows(), int(nv), value, out_.grad,
                                       margin_.data(), lo, hi, k_, push_, C + row_ * ldC, ldC, 1,
                                       u + row_, 1, accel, brake, outer_lo, outer_hi);
    ev_.apply_fade(counts_.count, out_.distance, margin_.data(), lo, hi, C + row_ * ldC, ldC, 1,
                   u + row_, 1);
    return ok && finite;
  }

  /// Counts of the last evaluation.
  const NearFieldCounts& counts() const { return counts_; }

 private:
  NearFieldEvaluator& ev_;
  NearFieldOutput out_;
  double* placements_;
  std::vector<double> own_;
  std::vector<int64_t> hull_joint_;
  std::vector<Eigen::Matrix3d> R_;
  std::vector<Eigen::Vector3d> t_;
  std::vector<double> pair_margin_, J_, margin_;
  double k_, push_;
  Eigen::Index row_;
  NearFieldCounts counts_;
};

/// The near field's rows at the step's last kinematics into its QP (see NearFieldRows).
inline bool fill_near_field_rows(NearFieldRows& rows, ControlStep& s) {
  return rows(s.kinematics(), s.l_box().data(), s.u_box().data(), s.C().data(),
              int64_t(s.C().cols()), s.u().data(), s.acceleration(), s.brake(), s.outer_lo(),
              s.outer_hi());
}

/// Let `step` fill the near field's rows in every evaluate() (replaces any previous function).
inline void attach_near_field(ControlStep& step, std::shared_ptr<NearFieldRows> rows) {
  step.set_extra_rows([rows](ControlStep& s) { return fill_near_field_rows(*rows, s); });
}

}  // namespace multiarm_sca
