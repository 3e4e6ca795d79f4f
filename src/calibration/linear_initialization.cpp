#include "semvs/calibration/linear_initialization.hpp"

#include "semvs/core/pose.hpp"
#include "semvs/core/status.hpp"

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

namespace semvs {

namespace {

vpHomogeneousMatrix makePose(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = R;
  M.topRightCorner<3, 1>() = t;
  return toVisp(M);
}

Eigen::Matrix3d nearestRotation(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) D(2, 2) = -1;
  return svd.matrixU() * D * svd.matrixV().transpose();
}

double rotationAngle(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B) {
  return Eigen::AngleAxisd(A.transpose() * B).angle();
}

// Zhang's row v_ij for b = (B11, B12, B22, B13, B23, B33).
Eigen::Matrix<double, 1, 6> zhangRow(const Eigen::Matrix3d& H, int i, int j) {
  const Eigen::Vector3d hi = H.col(i), hj = H.col(j);
  Eigen::Matrix<double, 1, 6> v;
  v << hi(0) * hj(0), hi(0) * hj(1) + hi(1) * hj(0), hi(1) * hj(1), hi(2) * hj(0) + hi(0) * hj(2),
      hi(2) * hj(1) + hi(1) * hj(2), hi(2) * hj(2);
  return v;
}

}  // namespace

Eigen::Matrix3d estimateHomography(const std::vector<Eigen::Vector3d>& oX,
                                   const std::vector<Eigen::Vector2d>& uv) {
  const int n = static_cast<int>(oX.size());
  if (n < 4 || uv.size() != oX.size()) throw Error("estimateHomography: need >= 4 matching points");
  // Hartley normalization of both point sets so that the DLT is well conditioned.
  auto normalization = [](const std::vector<Eigen::Vector2d>& p) {
    Eigen::Vector2d m = Eigen::Vector2d::Zero();
    for (const auto& q : p) m += q;
    m /= p.size();
    double d = 0;
    for (const auto& q : p) d += (q - m).norm();
    d /= p.size();
    const double s = d > 0 ? std::sqrt(2.0) / d : 1.0;
    Eigen::Matrix3d T;
    T << s, 0, -s * m.x(), 0, s, -s * m.y(), 0, 0, 1;
    return T;
  };
  std::vector<Eigen::Vector2d> xy(n);
  for (int i = 0; i < n; ++i) xy[i] = oX[i].head<2>();
  const Eigen::Matrix3d Ta = normalization(xy), Tb = normalization(uv);
  Eigen::MatrixXd A(2 * n, 9);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d a = Ta * Eigen::Vector3d(xy[i].x(), xy[i].y(), 1);
    const Eigen::Vector3d b = Tb * Eigen::Vector3d(uv[i].x(), uv[i].y(), 1);
    A.row(2 * i) << a.transpose(), 0, 0, 0, -b.x() * a.transpose();
    A.row(2 * i + 1) << 0, 0, 0, a.transpose(), -b.y() * a.transpose();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd h = svd.matrixV().col(8);
  Eigen::Matrix3d Hn;
  Hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
  Eigen::Matrix3d H = Tb.inverse() * Hn * Ta;
  return H / H(2, 2);
}

Eigen::Matrix<double, 2, 3> estimateAffine(const std::vector<Eigen::Vector3d>& oX,
                                           const std::vector<Eigen::Vector2d>& uv) {
  const int n = static_cast<int>(oX.size());
  if (n < 3 || uv.size() != oX.size()) throw Error("estimateAffine: need >= 3 matching points");
  Eigen::MatrixXd A(n, 3);
  Eigen::MatrixXd B(n, 2);
  for (int i = 0; i < n; ++i) {
    A.row(i) << oX[i].x(), oX[i].y(), 1;
    B.row(i) << uv[i].x(), uv[i].y();
  }
  const Eigen::MatrixXd M = A.colPivHouseholderQr().solve(B);  // 3x2
  return M.transpose();
}

LinearCalibration linearPerspective(const std::vector<Eigen::Vector3d>& oX,
                                    const std::vector<std::vector<Eigen::Vector2d>>& views, double cx,
                                    double cy) {
  LinearCalibration out;
  const int n = static_cast<int>(views.size());
  // Pixels normalized to about [-1, 1] around the image centre: T K keeps K upper triangular with zero skew.
  const double s = std::max(1.0, std::max(cx, cy));
  Eigen::Matrix3d T;
  T << 1 / s, 0, -cx / s, 0, 1 / s, -cy / s, 0, 0, 1;
  std::vector<Eigen::Matrix3d> H(n);
  for (int i = 0; i < n; ++i) {
    H[i] = T * estimateHomography(oX, views[i]);
    H[i] /= H[i].norm();
  }

  // Solve for B = K^-T K^-1 (up to scale) with zero skew; `fixed_pp` also sets u0 = v0 = centre.
  auto solve = [&](bool fixed_pp, Eigen::Matrix3d* K, std::string* why) {
    std::vector<int> cols = fixed_pp ? std::vector<int>{0, 2, 5} : std::vector<int>{0, 2, 3, 4, 5};
    const int m = static_cast<int>(cols.size());
    Eigen::MatrixXd V(2 * n, m);
    for (int i = 0; i < n; ++i) {
      const Eigen::Matrix<double, 1, 6> v12 = zhangRow(H[i], 0, 1);
      const Eigen::Matrix<double, 1, 6> d = zhangRow(H[i], 0, 0) - zhangRow(H[i], 1, 1);
      for (int c = 0; c < m; ++c) {
        V(2 * i, c) = v12(cols[c]);
        V(2 * i + 1, c) = d(cols[c]);
      }
    }
    if (V.rows() < m - 1) {
      *why = "too few views";
      return false;
    }
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(V, Eigen::ComputeFullV);
    const Eigen::VectorXd bs = svd.matrixV().col(m - 1);
    Eigen::Matrix<double, 6, 1> b = Eigen::Matrix<double, 6, 1>::Zero();
    for (int c = 0; c < m; ++c) b(cols[c]) = bs(c);
    const double B11 = b(0), B22 = b(2), B13 = b(3), B23 = b(4), B33 = b(5);
    if (B11 == 0 || B22 == 0) {
      *why = "B is singular";
      return false;
    }
    const double u0 = -B13 / B11, v0 = -B23 / B22;
    const double lambda = B33 - B13 * B13 / B11 - B23 * B23 / B22;
    const double a2 = lambda / B11, b2 = lambda / B22;
    if (!(a2 > 0) || !(b2 > 0)) {
      *why = "B is not positive definite (the views do not show enough perspective)";
      return false;
    }
    *K << std::sqrt(a2), 0, u0, 0, std::sqrt(b2), v0, 0, 0, 1;
    return true;
  };

  Eigen::Matrix3d Kn;
  std::string why_free, why_fixed;
  bool fixed_pp = false;
  bool ok = solve(false, &Kn, &why_free);
  // The principal point must lie in the image (|u0 - cx| < s in normalized units) to be believed.
  if (ok && (std::abs(Kn(0, 2)) > 1.0 || std::abs(Kn(1, 2)) > 1.0)) {
    ok = false;
    why_free = "principal point outside the image";
  }
  if (!ok) {
    fixed_pp = true;
    ok = solve(true, &Kn, &why_fixed);
  }
  if (!ok) {
    out.message =
        "Zhang's method failed: " + why_free + "; with the principal point at the centre: " + why_fixed;
    return out;
  }
  const Eigen::Matrix3d K = T.inverse() * Kn;
  out.px = K(0, 0);
  out.py = K(1, 1);
  out.u0 = K(0, 2);
  out.v0 = K(1, 2);
  const Eigen::Matrix3d Kinv = K.inverse();
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix3d G = Kinv * T.inverse() * H[i];
    double lambda = 1.0 / G.col(0).norm();
    Eigen::Vector3d t = lambda * G.col(2);
    if (t.z() < 0) {  // the pattern is in front of the camera
      lambda = -lambda;
      t = -t;
    }
    Eigen::Matrix3d R;
    R.col(0) = lambda * G.col(0);
    R.col(1) = lambda * G.col(1);
    R.col(2) = R.col(0).cross(R.col(1));
    out.cMo.push_back(makePose(nearestRotation(R), t));
  }
  std::ostringstream msg;
  msg << "Zhang's method"
      << (fixed_pp ? " with the principal point at the image centre (" + why_free + ")" : "")
      << ": px=" << out.px << " py=" << out.py << " u0=" << out.u0 << " v0=" << out.v0;
  out.message = msg.str();
  out.ok = true;
  return out;
}

std::array<Eigen::Matrix3d, 2> orthographicRotations(const Eigen::Matrix2d& N0) {
  // The top-left block of a rotation has singular values (1, cos(tilt)); clamp the noisy estimate to that.
  Eigen::JacobiSVD<Eigen::Matrix2d> svd(N0, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const double s2 = std::min(1.0, svd.singularValues()(1) / std::max(1e-300, svd.singularValues()(0)));
  const Eigen::Matrix2d N = svd.matrixU() * Eigen::Vector2d(1.0, s2).asDiagonal() * svd.matrixV().transpose();
  // I - N^T N = (1 - s2^2) v2 v2^T: the third components (z1, z2) of the first two columns, up to sign.
  const Eigen::Vector2d z = std::sqrt(std::max(0.0, 1 - s2 * s2)) * svd.matrixV().col(1);
  std::array<Eigen::Matrix3d, 2> out;
  for (int branch = 0; branch < 2; ++branch) {
    const double sign = branch == 0 ? 1.0 : -1.0;
    Eigen::Matrix3d R;
    R.col(0) << N(0, 0), N(1, 0), sign * z(0);
    R.col(1) << N(0, 1), N(1, 1), sign * z(1);
    R.col(2) = R.col(0).cross(R.col(1));
    out[branch] = nearestRotation(R);
  }
  return out;
}

LinearCalibration linearParallel(const std::vector<Eigen::Vector3d>& oX,
                                 const std::vector<std::vector<Eigen::Vector2d>>& views, double cx, double cy,
                                 bool with_skew, const ParallelBranchRule& rule) {
  LinearCalibration out;
  const int n = static_cast<int>(views.size());
  if (n < 3) {
    out.message = "the parallel model's linear start needs >= 3 views";
    return out;
  }
  std::vector<Eigen::Matrix2d> A(n), S(n);
  std::vector<Eigen::Vector2d> b(n);
  double scale = 0;
  for (int i = 0; i < n; ++i) {
    const Eigen::Matrix<double, 2, 3> M = estimateAffine(oX, views[i]);
    A[i] = M.leftCols<2>();
    b[i] = M.col(2);
    S[i] = A[i] * A[i].transpose();
    scale += 0.5 * S[i].trace() / n;
  }
  for (auto& s : S) s /= scale;  // O(1) entries for the solves below

  // w = (w11, w22, w12). Residual of view i: det(w - S_i) (zero for the true w).
  auto residuals = [&](const Eigen::Vector3d& w, Eigen::VectorXd* r, Eigen::MatrixXd* J) {
    r->resize(n);
    J->resize(n, 3);
    for (int i = 0; i < n; ++i) {
      const double m11 = w(0) - S[i](0, 0), m22 = w(1) - S[i](1, 1), m12 = w(2) - S[i](0, 1);
      (*r)(i) = m11 * m22 - m12 * m12;
      J->row(i) << m22, m11, -2 * m12;
    }
  };
  auto cost = [&](const Eigen::Vector3d& w) {
    Eigen::VectorXd r;
    Eigen::MatrixXd J;
    residuals(w, &r, &J);
    return r.squaredNorm();
  };
  const int nu = with_skew ? 3 : 2;
  // Damped Gauss-Newton from a start; w12 stays 0 without skew.
  auto refine = [&](Eigen::Vector3d w) {
    double mu = 1e-6, c = cost(w);
    for (int it = 0; it < 100; ++it) {
      Eigen::VectorXd r;
      Eigen::MatrixXd J;
      residuals(w, &r, &J);
      const Eigen::MatrixXd Ju = J.leftCols(nu);
      Eigen::MatrixXd H = Ju.transpose() * Ju;
      const Eigen::VectorXd g = Ju.transpose() * r;
      bool improved = false;
      for (int k = 0; k < 20 && !improved; ++k) {
        Eigen::MatrixXd Hd = H;
        for (int j = 0; j < nu; ++j) Hd(j, j) += mu * std::max(H(j, j), 1e-12);
        const Eigen::VectorXd step = Hd.ldlt().solve(-g);
        Eigen::Vector3d wn = w;
        wn.head(nu) += step;
        const double cn = cost(wn);
        if (cn < c) {
          improved = (c - cn) > 1e-15 * c;
          w = wn;
          c = cn;
          mu = std::max(1e-12, mu / 10);
          if (!improved) return w;
        } else {
          mu *= 10;
        }
      }
      if (!improved) break;
    }
    return w;
  };

  // Starts: the least-squares solution with d = det(w) as a fourth unknown (enough views), and the view
  // that is least foreshortened (largest det S), for which w = S if it is frontal.
  std::vector<Eigen::Vector3d> starts;
  int ref = 0;
  for (int i = 1; i < n; ++i)
    if (S[i].determinant() > S[ref].determinant()) ref = i;
  starts.emplace_back(S[ref](0, 0), S[ref](1, 1), with_skew ? S[ref](0, 1) : 0.0);
  if (n >= nu + 2) {
    // -S22 w11 - S11 w22 + 2 S12 w12 + d = -det S
    Eigen::MatrixXd L(n, nu + 1);
    Eigen::VectorXd rhs(n);
    for (int i = 0; i < n; ++i) {
      L(i, 0) = -S[i](1, 1);
      L(i, 1) = -S[i](0, 0);
      if (with_skew) L(i, 2) = 2 * S[i](0, 1);
      L(i, nu) = 1;
      rhs(i) = -S[i].determinant();
    }
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(L, Eigen::ComputeThinU | Eigen::ComputeThinV);
    const Eigen::VectorXd sv = svd.singularValues();
    if (sv(sv.size() - 1) > 1e-9 * sv(0)) {
      const Eigen::VectorXd x = svd.solve(rhs);
      starts.emplace_back(x(0), x(1), with_skew ? x(2) : 0.0);
    }
  }
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  double best_cost = std::numeric_limits<double>::infinity();
  for (const auto& s0 : starts) {
    const Eigen::Vector3d w = refine(s0);
    const double c = cost(w);
    const bool pd = w(0) > 0 && w(1) > 0 && w(0) * w(1) - w(2) * w(2) > 0;
    if (pd && c < best_cost) {
      best = w;
      best_cost = c;
    }
  }
  if (!std::isfinite(best_cost)) {
    out.message = "the affine maps of the views do not give a positive definite K K^T";
    return out;
  }
  best *= scale;
  // K = [k11 k12; 0 k22] with K K^T = w.
  const double k22 = std::sqrt(best(1));
  const double k12 = best(2) / k22;
  const double k11 = std::sqrt(std::max(1e-300, best(0) - k12 * k12));
  Eigen::Matrix2d K;
  K << k11, k12, 0, k22;
  out.px = k11;
  out.py = k22;
  out.skew = k12 / k22;
  out.u0 = cx;
  out.v0 = cy;

  // Rotations, two branches each; then the branch rule.
  std::vector<std::array<Eigen::Matrix3d, 2>> branches(n);
  const Eigen::Matrix2d Kinv = K.inverse();
  for (int i = 0; i < n; ++i) branches[i] = orthographicRotations(Kinv * A[i]);
  std::vector<int> choice(n, 0);
  std::ostringstream msg;
  if (!rule.approximate_poses.empty()) {
    if (static_cast<int>(rule.approximate_poses.size()) != n)
      throw Error("linearParallel: " + std::to_string(rule.approximate_poses.size()) +
                  " approximate poses for " + std::to_string(n) + " views");
    for (int i = 0; i < n; ++i) {
      const Eigen::Matrix3d Rh = toEigen(rule.approximate_poses[i]).topLeftCorner<3, 3>();
      choice[i] = rotationAngle(branches[i][1], Rh) < rotationAngle(branches[i][0], Rh) ? 1 : 0;
    }
    msg << "tilt branches chosen by the approximate poses";
  } else {
    // Viewing direction (third row of cRo) in the pattern plane; the branches differ by its sign.
    Eigen::Matrix2d C = Eigen::Matrix2d::Zero();
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d z = branches[i][0].row(2).head<2>().transpose();
      C += z * z.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(C);
    Eigen::Vector2d d = es.eigenvectors().col(1);
    if (d.dot(rule.tilt_direction_hint) < 0) d = -d;
    int against = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d z = branches[i][0].row(2).head<2>().transpose();
      choice[i] = z.dot(d) < 0 ? 1 : 0;
      const Eigen::Vector2d zc = branches[i][choice[i]].row(2).head<2>().transpose();
      // A view whose tilt direction is more than 90 deg from the others' is a guess either way.
      if (zc.norm() > 0.02 && std::abs(zc.normalized().dot(d)) < 0.5) ++against;
    }
    msg << "tilt branches chosen by one common tilt side (principal direction " << d.transpose()
        << " in the pattern plane)";
    if (against > 0) msg << "; " << against << " view(s) tilted across it are ambiguous";
  }
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d t2 = Kinv * (b[i] - Eigen::Vector2d(cx, cy));
    out.cMo.push_back(makePose(branches[i][choice[i]], Eigen::Vector3d(t2.x(), t2.y(), 0.0)));
  }
  std::ostringstream head;
  head << "affine maps: px=" << out.px << " py=" << out.py
       << (with_skew ? " skew=" + std::to_string(out.skew) : "") << "; " << msg.str();
  out.message = head.str();
  out.ok = true;
  return out;
}

}  // namespace semvs
