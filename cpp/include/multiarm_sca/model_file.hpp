// The Γ model file (format "multiarm-sca-gamma", versions 1–4 of kind "gamma"), read and validated exactly
// as src/multiarm_sca/runtime/model_file.py reads it: keys, dtypes, shapes, finiteness, value
// ranges, distance pairs, JSON metadata and the SHA-256 checksum. See that module for the
// meaning of each field.
#pragma once

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstring>
#include <map>
#include <stdexcept>
#include <cmath>
#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "multiarm_sca/npz.hpp"

namespace multiarm_sca {

inline constexpr const char* kFormat = "multiarm-sca-gamma";
inline constexpr int kFormatVersion = 4;

/// A model file (or model arrays) is unreadable, malformed, or does not match its scene.
/// `what()` is "model file NAME: problem" (or "model arrays: problem").
class ModelFormatError : public std::runtime_error {
 public:
  ModelFormatError(const std::string& path, const std::string& problem)
      : std::runtime_error(where(path) + ": " + problem), path_(path), problem_(problem) {}
  const std::string& path() const { return path_; }
  const std::string& problem() const { return problem_; }

 private:
  static std::string where(const std::string& path) {
    if (path.empty()) return "model arrays";
    const size_t s = path.find_last_of('/');
    return "model file " + (s == std::string::npos ? path : path.substr(s + 1));
  }
  std::string path_, problem_;
};

/// The content of a model file. Matrices are row-major as stored.
struct ModelFile {
  int64_t format_version = kFormatVersion;
  size_t n_support = 0, n_features = 0;
  std::vector<double> support_vectors;  ///< (n_support, n_features) row-major, scaled space
  std::vector<double> coef;             ///< (n_support,)
  double rbf_gamma = 0, bias = 0, offset = 0;
  std::vector<double> feature_mean, feature_scale;  ///< (n_features,)
  std::vector<int64_t> feature_columns;             ///< (3m,) columns of the scene's φ
  std::vector<int64_t> distance_pairs;              ///< (k, 2) row-major point indices
  /// λ [m] > 0: ψ is exp(−d/λ) of the distance pairs alone; 0: [φ_c ; d] (version 4)
  double proximity_length = 0;
  std::string arms[2];
  std::string scene_fingerprint;
  std::string metadata;  ///< JSON object text
  std::string checksum;

  size_t n_pairs() const { return distance_pairs.size() / 2; }

  /// Raise ModelFormatError unless the file was trained for the scene with this fingerprint.
  void check_fingerprint(const std::string& expected, const std::string& path = "") const {
    if (scene_fingerprint != expected)
      throw ModelFormatError(path, "scene fingerprint " + scene_fingerprint.substr(0, 8) +
                                       "… does not match the scene (" + expected.substr(0, 8) +
                                       "…)");
  }
};

namespace detail {

/// A strict JSON syntax check as Python's json.loads (which also takes NaN and ±Infinity);
/// returns the type of the top-level value ('o' object, 'a' array, 's', 'n', 'l' literal) or
/// throws std::invalid_argument with a position.
class JsonCheck {
 public:
  explicit JsonCheck(const std::string& s) : s_(s) {}
  char run() {
    ws();
    const char t = value(0);
    ws();
    if (i_ != s_.size()) fail("Extra data");
    return t;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw std::invalid_argument(what + ": char " + std::to_string(i_));
  }
  void ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r'))
      ++i_;
  }
  bool lit(const char* w) {
    const size_t n = std::strlen(w);
    if (s_.compare(i_, n, w) == 0) {
      i_ += n;
      return true;
    }
    return false;
  }
  char value(int depth) {
    if (depth > 1000) fail("Nesting too deep");
    if (i_ >= s_.size()) fail("Expecting value");
    const char c = s_[i_];
    if (c == '{') {
      ++i_;
      ws();
      if (i_ < s_.size() && s_[i_] == '}') { ++i_; return 'o'; }
      for (;;) {
        ws();
        if (i_ >= s_.size() || s_[i_] != '"') fail("Expecting property name enclosed in double quotes");
        str();
        ws();
        if (i_ >= s_.size() || s_[i_] != ':') fail("Expecting ':' delimiter");
        ++i_;
        ws();
        value(depth + 1);
        ws();
        if (i_ < s_.size() && s_[i_] == ',') { ++i_; continue; }
        if (i_ < s_.size() && s_[i_] == '}') { ++i_; return 'o'; }
        fail("Expecting ',' delimiter");
      }
    }
    if (c == '[') {
      ++i_;
      ws();
      if (i_ < s_.size() && s_[i_] == ']') { ++i_; return 'a'; }
      for (;;) {
        ws();
        value(depth + 1);
        ws();
        if (i_ < s_.size() && s_[i_] == ',') { ++i_; continue; }
        if (i_ < s_.size() && s_[i_] == ']') { ++i_; return 'a'; }
        fail("Expecting ',' delimiter");
      }
    }
    if (c == '"') { str(); return 's'; }
    if (lit("true") || lit("false") || lit("null") || lit("NaN") || lit("Infinity") ||
        lit("-Infinity"))
      return 'l';
    number();
    return 'n';
  }
  void str() {
    ++i_;
    while (i_ < s_.size()) {
      const unsigned char c = s_[i_];
      if (c == '"') { ++i_; return; }
      if (c < 0x20) fail("Invalid control character");
      if (c == '\\') {
        ++i_;
        if (i_ >= s_.size()) break;
        const char e = s_[i_];
        if (e == 'u') {
          if (i_ + 4 >= s_.size()) fail("Invalid \\uXXXX escape");
          for (int k = 1; k <= 4; ++k)
            if (!std::isxdigit(static_cast<unsigned char>(s_[i_ + k]))) fail("Invalid \\uXXXX escape");
          i_ += 4;
        } else if (std::string("\"\\/bfnrt").find(e) == std::string::npos) {
          fail("Invalid \\escape");
        }
      }
      ++i_;
    }
    fail("Unterminated string starting at");
  }
  void number() {
    const size_t b = i_;
    if (i_ < s_.size() && s_[i_] == '-') ++i_;
    if (i_ < s_.size() && s_[i_] == '0') {
      ++i_;
    } else if (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) {
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
    } else {
      i_ = b;
      fail("Expecting value");
    }
    if (i_ < s_.size() && s_[i_] == '.') {
      const size_t d = ++i_;
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
      if (i_ == d) { i_ = b; fail("Expecting value"); }
    }
    if (i_ < s_.size() && (s_[i_] == 'e' || s_[i_] == 'E')) {
      const size_t save = i_++;
      if (i_ < s_.size() && (s_[i_] == '+' || s_[i_] == '-')) ++i_;
      const size_t d = i_;
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
      if (i_ == d) i_ = save;  // Python reads "1e" as 1 followed by extra data
    }
  }
  const std::string& s_;
  size_t i_ = 0;
};

/// Shortest round-trip text of a double (like Python's repr for the usual values).
inline std::string fmt_g(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, r.ptr);
  if (s.find_first_of(".en") == std::string::npos) s += ".0";
  return s;
}

}  // namespace detail

/// Validate the arrays of a model file as model_file.validate_arrays does (same checks, same
/// order, the same problem text where it matters) and build the ModelFile.
inline ModelFile model_from_arrays(const std::map<std::string, NpyArray>& arrays,
                                   const std::string& path = "") {
  auto fail = [&](const std::string& problem) { throw ModelFormatError(path, problem); };
  struct Field {
    const char* name;
    char kind;
    size_t ndim;
  };
  static const Field schema_all[] = {
      {"format", 'U', 0},          {"format_version", 'i', 0}, {"support_vectors", 'f', 2},
      {"coef", 'f', 1},            {"rbf_gamma", 'f', 0},      {"bias", 'f', 0},
      {"offset", 'f', 0},          {"feature_mean", 'f', 1},   {"feature_scale", 'f', 1},
      {"feature_columns", 'i', 1}, {"distance_pairs", 'i', 2}, {"proximity_length", 'f', 0},
      {"kind", 'U', 0},            {"arms", 'U', 1},
      {"scene_fingerprint", 'U', 0}, {"metadata", 'U', 0}};
  int64_t version = kFormatVersion;
  auto it = arrays.find("format_version");
  if (it != arrays.end() && (it->second.kind == 'i' || it->second.kind == 'u') &&
      it->second.ndim() == 0)
    version = int64_t(it->second.number(0));
  std::vector<Field> schema;
  for (const Field& f : schema_all) {
    const std::string name = f.name;
    if ((version >= 2 || name != "distance_pairs") && (version >= 3 || name != "kind") &&
        (version >= 4 || name != "proximity_length"))
      schema.push_back(f);
  }
  std::set<std::string> expected;
  for (const Field& f : schema) expected.insert(f.name);
  expected.insert("checksum");
  std::vector<std::string> missing, extra;
  for (const auto& k : expected)
    if (!arrays.count(k)) missing.push_back(k);
  for (const auto& kv : arrays)
    if (!expected.count(kv.first)) extra.push_back(kv.first);
  auto join = [](const std::vector<std::string>& v) {
    std::string s;
    for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + v[i];
    return s;
  };
  if (!missing.empty()) fail("missing key(s) " + join(missing));
  if (!extra.empty()) fail("unexpected key(s) " + join(extra));
  const NpyArray& fmt = arrays.at("format");
  if (fmt.kind == 'U' && fmt.ndim() == 0 && fmt.text(0) != kFormat)
    fail("format is '" + fmt.text(0) + "', expected '" + kFormat + "'");
  if (version < 1 || version > 4)
    fail("format version " + std::to_string(version) +
         " is not supported (this package reads versions 1, 2, 3, 4)");
  if (version >= 3) {
    const NpyArray& kind = arrays.at("kind");
    const std::string k = kind.kind == 'U' && kind.size() > 0 ? kind.text(0) : kind.dtype_str();
    if (k != "gamma") fail("kind is '" + k + "', expected 'gamma'");
  }
  for (const Field& f : schema) {
    const NpyArray& a = arrays.at(f.name);
    if (a.kind != f.kind || (f.kind != 'U' && a.itemsize != 8)) {
      const char* want = f.kind == 'f' ? "float64" : f.kind == 'i' ? "int64" : "str";
      fail(std::string("'") + f.name + "' has dtype " + a.dtype_str() + ", expected " + want);
    }
    if (a.ndim() != f.ndim)
      fail(std::string("'") + f.name + "' has shape " + a.shape_str() + ", expected " +
           std::to_string(f.ndim) + " dimension(s)");
    if (f.kind == 'f')
      for (size_t i = 0; i < a.size(); ++i)
        if (!std::isfinite(a.number(i)))
          fail(std::string("'") + f.name + "' contains non-finite values");
  }
  const NpyArray& sv = arrays.at("support_vectors");
  const size_t n_sv = sv.shape[0], n_feat = sv.shape[1];
  if (n_sv == 0 || n_feat == 0)
    fail("'support_vectors' has shape " + sv.shape_str() +
         ": it needs at least one vector and feature");
  const NpyArray& coef = arrays.at("coef");
  if (coef.shape[0] != n_sv)
    fail("'coef' has shape " + coef.shape_str() + ", expected (" + std::to_string(n_sv) +
         ",) like support_vectors");
  for (const char* name : {"feature_mean", "feature_scale"})
    if (arrays.at(name).shape[0] != n_feat)
      fail(std::string("'") + name + "' has shape " + arrays.at(name).shape_str() +
           ", expected (" + std::to_string(n_feat) + ",)");
  ModelFile m;
  m.format_version = version;
  m.n_support = n_sv;
  m.n_features = n_feat;
  const NpyArray& cols = arrays.at("feature_columns");
  const size_t n_cols = cols.shape[0];
  size_t n_pairs = 0;
  if (arrays.count("proximity_length")) {
    m.proximity_length = arrays.at("proximity_length").number(0);
    if (!(m.proximity_length >= 0))
      fail("'proximity_length': proximity length must be a finite number ≥ 0 [m], got " +
           detail::fmt_g(m.proximity_length));
  }
  if (arrays.count("distance_pairs")) {
    const NpyArray& pa = arrays.at("distance_pairs");
    n_pairs = pa.shape[0];
    // check_pairs: shape (k, 2)
    const bool shape_ok = pa.shape[1] == 2 || pa.shape[0] == 0;
    if (m.proximity_length > 0) {
      if (!n_pairs) fail("a proximity input (proximity_length > 0) needs distance pairs");
      if (n_pairs != n_feat)
        fail("'distance_pairs' (" + std::to_string(n_pairs) + ") make " +
             std::to_string(n_pairs) + " proximity features, the support vectors have " +
             std::to_string(n_feat));
    } else if (n_cols + n_pairs != n_feat)
      fail("'feature_columns' (" + std::to_string(n_cols) + ") and 'distance_pairs' (" +
           std::to_string(n_pairs) + ") make " + std::to_string(n_cols + n_pairs) +
           " features, the support vectors have " + std::to_string(n_feat));
    if (n_pairs) {
      if (n_cols % 3)
        fail("'feature_columns' has " + std::to_string(n_cols) +
             " entries: distances need whole points (3 each)");
      if (!shape_ok)
        fail("'distance_pairs': distance pairs have shape " + pa.shape_str() +
             ", expected (k, 2)");
      const int64_t n_points = int64_t(n_cols / 3);
      int64_t lo = 0, hi = 0;
      for (size_t i = 0; i < pa.size(); ++i) {
        const int64_t v = pa.int64(i);
        lo = i ? std::min(lo, v) : v;
        hi = i ? std::max(hi, v) : v;
      }
      if (lo < 0 || hi >= n_points)
        fail("'distance_pairs': distance pairs index points outside 0…" +
             std::to_string(n_points - 1));
      for (size_t l = 0; l < n_pairs; ++l)
        if (pa.int64(2 * l) == pa.int64(2 * l + 1))
          fail("'distance_pairs': a distance pair joins a point to itself");
      for (size_t i = 0; i < pa.size(); ++i) m.distance_pairs.push_back(pa.int64(i));
    }
  } else if (n_cols != n_feat) {
    fail("'feature_columns' (" + std::to_string(n_cols) + ") and 'distance_pairs' (0) make " +
         std::to_string(n_cols) + " features, the support vectors have " +
         std::to_string(n_feat));
  }
  const NpyArray& scale = arrays.at("feature_scale");
  for (size_t i = 0; i < n_feat; ++i)
    if (!(scale.number(i) > 0)) fail("'feature_scale' must be > 0");
  m.rbf_gamma = arrays.at("rbf_gamma").number(0);
  if (!(m.rbf_gamma > 0)) fail("'rbf_gamma' must be > 0, got " + detail::fmt_g(m.rbf_gamma));
  m.offset = arrays.at("offset").number(0);
  if (m.offset < 0) fail("'offset' must be ≥ 0, got " + detail::fmt_g(m.offset));
  std::set<int64_t> seen;
  bool cols_ok = true;
  for (size_t i = 0; i < n_cols; ++i) {
    const int64_t c = cols.int64(i);
    cols_ok = cols_ok && c >= 0 && seen.insert(c).second;
    m.feature_columns.push_back(c);
  }
  if (!cols_ok) fail("'feature_columns' must be distinct non-negative column indices");
  const NpyArray& arms = arrays.at("arms");
  if (arms.shape[0] != 2 || arms.text(0) == arms.text(1)) {
    std::string list = "[";
    for (size_t i = 0; i < arms.size(); ++i) list += (i ? ", '" : "'") + arms.text(i) + "'";
    fail("'arms' must name two different arms, got " + list + "]");
  }
  m.metadata = arrays.at("metadata").text(0);
  try {
    if (detail::JsonCheck(m.metadata).run() != 'o') fail("'metadata' must be a JSON object");
  } catch (const std::invalid_argument& exc) {
    fail(std::string("'metadata' is not valid JSON: ") + exc.what());
  }
  const NpyArray& c = arrays.at("checksum");
  if (c.kind != 'U' || c.ndim() != 0)
    fail("'checksum' has dtype " + c.dtype_str() + " and shape " + c.shape_str() +
         ", expected a str scalar");
  Sha256 h;
  for (const auto& kv : arrays) {  // std::map: sorted by name like Python's sorted()
    if (kv.first == "checksum") continue;
    h.update(kv.first);
    h.update(kv.second.bytes.data(), kv.second.bytes.size());
    h.update(kv.second.dtype_str());
    h.update(kv.second.shape_str());
  }
  const std::string actual = h.hexdigest();
  m.checksum = c.text(0);
  if (m.checksum != actual)
    fail("checksum mismatch (stored " + m.checksum.substr(0, 12) + "…, content " +
         actual.substr(0, 12) + "…): corrupted file");
  // the values
  m.support_vectors.resize(n_sv * n_feat);
  for (size_t i = 0; i < sv.size(); ++i) m.support_vectors[i] = sv.number(i);
  m.coef.resize(n_sv);
  for (size_t i = 0; i < n_sv; ++i) m.coef[i] = coef.number(i);
  m.bias = arrays.at("bias").number(0);
  m.feature_mean.resize(n_feat);
  m.feature_scale.resize(n_feat);
  for (size_t i = 0; i < n_feat; ++i) {
    m.feature_mean[i] = arrays.at("feature_mean").number(i);
    m.feature_scale[i] = scale.number(i);
  }
  m.arms[0] = arms.text(0);
  m.arms[1] = arms.text(1);
  m.scene_fingerprint = arrays.at("scene_fingerprint").text(0);
  return m;
}

/// Read and validate a model file (Python's read_model_file). Throws ModelFormatError naming
/// the file and the problem.
inline ModelFile read_model_file(const std::string& path) {
  std::vector<unsigned char> bytes;
  {
    std::ifstream probe(path, std::ios::binary);
    if (!probe) throw ModelFormatError(path, "no such file");
  }
  try {
    bytes = read_file_bytes(path);
  } catch (const NpzError& exc) {
    throw ModelFormatError(path, std::string("not a readable .npz archive: ") + exc.what());
  }
  if (!is_zipfile(bytes)) throw ModelFormatError(path, "not an .npz archive");
  std::map<std::string, NpyArray> arrays;
  try {
    arrays = read_npz(bytes);
  } catch (const NpzError& exc) {
    const std::string what = exc.what();
    if (what.find("allow_pickle") != std::string::npos)
      throw ModelFormatError(path, "cannot read without pickle: " + what);
    throw ModelFormatError(path, "not a readable .npz archive: " + what);
  }
  // the model kind first (format v3): a clearance model is not a Γ model
  auto kind = arrays.find("kind");
  if (kind != arrays.end()) {
    const NpyArray& k = kind->second;
    if (k.kind != 'U' || k.ndim() != 0)
      throw ModelFormatError(path, "'kind' has dtype " + k.dtype_str() + ", expected a str scalar");
    const std::string name = k.text(0);
    if (name == "clearance")
      throw ModelFormatError(path, "is a clearance model, not a Γ model (use load_model)");
    if (name != "gamma")
      throw ModelFormatError(path, "unknown model kind '" + name + "' (kinds: gamma, clearance)");
  }
  return model_from_arrays(arrays, path);
}

}  // namespace multiarm_sca
