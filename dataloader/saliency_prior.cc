// Saliency prior: OpenCV StaticSaliencyFineGrained (contrib saliency module), Otsu threshold, salient = foreground.
#include <opencv2/imgproc.hpp>
#ifdef D3FLOW_DATALOADER_HAS_SALIENCY
#include <opencv2/saliency.hpp>
#endif

#include "common/error.h"
#include "dataloader/priors.h"

namespace d3flow {
namespace data {

namespace {

class SaliencyPrior : public PriorMaskProvider {
 public:
  std::string kind() const override { return "saliency"; }
  ImageU8 Compute(const PriorInput& in) override {
    if (!in.rgb || in.rgb->empty()) throw InvalidArgument("prior 'saliency' needs an RGB image");
    const ImageU8& im = *in.rgb;
    cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr, sal;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
#ifdef D3FLOW_DATALOADER_HAS_SALIENCY
    if (!algo_) algo_ = cv::saliency::StaticSaliencyFineGrained::create();
    if (!algo_->computeSaliency(bgr, sal) || sal.empty())
      throw InvalidArgument("prior 'saliency': OpenCV computeSaliency failed");
#else
    throw InvalidArgument("prior 'saliency' needs OpenCV's contrib saliency module, which this build lacks");
#endif
    cv::Mat s8;
    if (sal.depth() == CV_8U) {
      s8 = sal;
    } else {
      cv::normalize(sal, s8, 0, 255, cv::NORM_MINMAX, CV_8U);
    }
    if (s8.channels() > 1) cv::cvtColor(s8, s8, cv::COLOR_BGR2GRAY);
    cv::GaussianBlur(s8, s8, cv::Size(5, 5), 0);
    cv::Mat fg;
    cv::threshold(s8, fg, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
    ImageU8 out(im.width, im.height, 1);
    for (int y = 0; y < im.height; ++y)
      for (int x = 0; x < im.width; ++x) out.at(y, x) = fg.at<uint8_t>(y, x) ? 0 : 1;
    return out;
  }

 private:
#ifdef D3FLOW_DATALOADER_HAS_SALIENCY
  cv::Ptr<cv::saliency::StaticSaliencyFineGrained> algo_;
#endif
};

}  // namespace

std::unique_ptr<PriorMaskProvider> MakeSaliencyPrior() { return std::make_unique<SaliencyPrior>(); }

}  // namespace data
}  // namespace d3flow
