#include "engine/env_grid.h"

#include <cmath>
#include <cstdlib>

#include "engine/core/error.h"

namespace strehl {

namespace {
const std::vector<std::string> kKeys = {"r0", "magnitude", "gain", "gain_hddm", "gain_tt", "gain_nl"};

double parse_number(const std::string& token, const std::string& what) {
  char* end = nullptr;
  const double v = std::strtod(token.c_str(), &end);
  if (token.empty() || *end != '\0' || !std::isfinite(v)) fail(what, ": '", token, "' is not a number");
  return v;
}

std::vector<std::string> split(const std::string& text, char sep) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t pos = text.find(sep, start);
    parts.push_back(text.substr(start, pos == std::string::npos ? std::string::npos : pos - start));
    if (pos == std::string::npos) return parts;
    start = pos + 1;
  }
}

bool is_gain(const std::string& key) { return key.rfind("gain", 0) == 0; }
}  // namespace

std::vector<double> parse_values(const std::string& text, const std::string& what) {
  std::vector<double> values;
  if (text.find(':') != std::string::npos) {
    const auto parts = split(text, ':');
    if (parts.size() != 3) fail(what, ": '", text, "' must be first:last:count");
    const double first = parse_number(parts[0], what), last = parse_number(parts[1], what);
    const double count = parse_number(parts[2], what);
    if (count < 1 || count != std::floor(count) || count > 100000) fail(what, ": count '", parts[2], "' must be a whole number >= 1");
    for (int i = 0; i < int(count); ++i) values.push_back(count == 1 ? first : first + (last - first) * i / (count - 1));
  } else {
    for (const auto& token : split(text, ',')) values.push_back(parse_number(token, what));
  }
  return values;
}

Variation parse_variation(const std::string& text) {
  const size_t eq = text.find('=');
  if (eq == std::string::npos) fail("--vary '", text, "': expected key=values, e.g. r0=0.08,0.12 or gain=0.1:0.99:12");
  Variation v;
  v.key = text.substr(0, eq);
  bool known = false;
  for (const auto& k : kKeys) known = known || k == v.key;
  if (!known) fail("--vary '", text, "': unknown key '", v.key, "' (allowed: r0, magnitude, gain, gain_hddm, gain_tt, gain_nl)");
  v.values = parse_values(text.substr(eq + 1), "--vary " + v.key);
  for (double x : v.values) {
    if (v.key == "r0" && x <= 0) fail("--vary r0: ", x, " must be > 0 (metres at 500 nm)");
    if (v.key == "magnitude" && (x < -5 || x > 25)) fail("--vary magnitude: ", x, " must be in [-5, 25]");
    if (is_gain(v.key) && (x < 0 || x > 2)) fail("--vary ", v.key, ": ", x, " must be in [0, 2]");
  }
  return v;
}

std::vector<EnvSetting> expand_grid(const SystemConfig& config, int seeds, const std::vector<Variation>& variations) {
  STREHL_REQUIRE(seeds >= 1, "seeds = ", seeds, " must be >= 1");
  for (size_t i = 0; i < variations.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      STREHL_REQUIRE(variations[i].key != variations[j].key, "--vary ", variations[i].key, " is given twice");
  // One batch steps every environment together: refuse a count no machine holds before building it.
  double cases = 1;
  for (const Variation& v : variations) cases *= double(v.values.size());
  STREHL_REQUIRE(cases * seeds <= kMaxBatchEnvs, seeds, " seeds x ", (long long)cases, " combinations of values = ",
                 (long long)(cases * seeds), " environments in one batch; at most ", kMaxBatchEnvs,
                 " (fewer seeds or values, or several runs)");
  std::vector<EnvSetting> grid;
  EnvSetting base;
  base.condition = {config.loop.seed, config.atmosphere.r0_m, config.wfs.magnitude};
  base.gain_hddm = config.control.gain_hddm;
  base.gain_tt = config.control.gain_tt;
  base.gain_nl = config.control.gain_nl;
  // Odometer over the variations (the first given varies slowest), then the seeds.
  std::vector<size_t> index(variations.size(), 0);
  while (true) {
    EnvSetting s = base;
    int case_index = 0;
    for (size_t v = 0; v < variations.size(); ++v) {
      const double x = variations[v].values[index[v]];
      const std::string& key = variations[v].key;
      if (key == "r0") s.condition.r0_m = x;
      else if (key == "magnitude") s.condition.magnitude = x;
      else if (key == "gain") s.gain_hddm = s.gain_tt = x;
      else if (key == "gain_hddm") s.gain_hddm = x;
      else if (key == "gain_nl") s.gain_nl = x;
      else s.gain_tt = x;
      if (!is_gain(key)) case_index = case_index * int(variations[v].values.size()) + int(index[v]);
    }
    s.case_index = case_index;
    for (int k = 0; k < seeds; ++k) {
      s.seed_index = k;
      s.condition.seed = config.loop.seed + uint32_t(k);
      grid.push_back(s);
    }
    size_t v = variations.size();
    while (v > 0) {
      --v;
      if (++index[v] < variations[v].values.size()) break;
      index[v] = 0;
      if (v == 0) return grid;
    }
    if (variations.empty()) return grid;
  }
}

std::vector<EnvCondition> conditions_of(const std::vector<EnvSetting>& settings) {
  std::vector<EnvCondition> out;
  for (const EnvSetting& s : settings) out.push_back(s.condition);
  return out;
}

std::vector<double> gains_of(const std::vector<EnvSetting>& settings, double EnvSetting::*gain) {
  std::vector<double> out;
  for (const EnvSetting& s : settings) out.push_back(s.*gain);
  return out;
}

}  // namespace strehl
