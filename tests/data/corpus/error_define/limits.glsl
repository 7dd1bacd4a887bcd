#pragma once
#if QUALITY > 2
#error QUALITY above 2 is not supported
#endif
