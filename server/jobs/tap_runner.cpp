#include "server/jobs/tap_runner.hpp"

#include <utility>

#include "server/jobs/observe.hpp"

namespace taplab::server {

TapRunner::TapRunner(const engine::Scene& scene, engine::Realization& real)
    : scene_(scene),
      real_(real),
      tap_protocol_(scene.protocol.type == engine::ProtocolType::tap),
      last_(tap_protocol_ ? scene.protocol.taps : 0),
      next_(0),
      steps_before_(real.simulation().steps()) {}

TapRunner::TapRunner(const engine::Scene& scene, engine::Realization& real, int last_tap,
                     std::vector<engine::Vec3> after_last, std::vector<engine::Vec3> before_last)
    : TapRunner(scene, real) {
  next_ = last_tap + 1;
  previous_ = std::move(after_last);
  before_previous_ = std::move(before_last);
}

bool TapRunner::done() const { return next_ > last_; }

TapResult TapRunner::next() {
  TapResult out;
  if (!tap_protocol_) out.record = real_.run_for_duration();
  else if (next_ == 0) out.record = real_.prepare();
  else out.record = real_.tap(next_);
  ++next_;
  out.steps = real_.simulation().steps() - steps_before_;
  steps_before_ = real_.simulation().steps();
  out.mobile = real_.mobile_positions();
  const int tap = out.record.tap;
  if (!observables_due(scene_, tap).empty()) {
    const engine::State& st = real_.simulation().state();
    const TapObservables obs = compute_observables(scene_, tap, st.x, st.n_mobile, previous_,
                                                   real_.simulation().model(), before_previous_);
    for (const auto& [name, result] : obs.results)
      if (result.contains("error"))
        out.observable_errors.push_back(name + ": " + result.at("error").get<std::string>());
    out.observables = to_store(obs);
  }
  before_previous_ = std::move(previous_);
  previous_ = out.mobile;
  return out;
}

}  // namespace taplab::server
