family: tag99
tags: []
